// Throughput of the batched onboard stack: UAV-control-periods per second per core, B x N
// batched with the full stack, and the cost per UAV at N = 6, 60, 600, 6000 at constant
// density (B x N = 6000 agents in every row, so the batch size is the same).
//
// Scene: each world's agents on a square grid 13 m apart (the paper's d_des) with a fixed
// sub-metre jitter, all moving at 5 m/s along x; every agent observes the agents within
// 20 m (the 8 grid neighbours in the bulk: constant density = constant observations per
// agent), stamped mid-period, with noise; with communication one velocity message per
// observation. VIO good, IMU noisy. The frames are built outside the timed region.
//
// Goals (issue 6): >= 500,000 UAV-periods/s/core; cost per UAV at N = 6000 <= 2x N = 60.
// Usage: bench_stack [--steps S] [--threads T] [--spread 0|1]
// (--spread: Algorithm 1's covariance propagation, velocity.spread_covariance, default 1)
#include <benchmark/benchmark.h>
#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "../../tests/cpp/stack_frame.hpp"
#include "swarmfly/stack.hpp"

namespace {
using namespace swarmfly;

using Frame = test_support::StackFrame;

constexpr double kSpacing = 13.0, kRange = 20.0, kSpeed = 5.0, kPeriod = 0.1;

Frame make_frame(int B, int N, int k, std::mt19937_64& rng) {
  std::normal_distribution<double> n01(0.0, 1.0);
  const int cols = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(N))));
  auto pos = [&](int w, int i) {
    const double jx = 0.8 * std::sin(1.7 * i + 0.3 * w), jy = 0.8 * std::cos(2.3 * i + w);
    return Vec2(kSpacing * (i % cols) + jx, kSpacing * (i / cols) + jy);
  };
  Frame f;
  const double t = kPeriod * (k + 1);
  for (int w = 0; w < B; ++w)
    for (int i = 0; i < N; ++i) {
      const int ci = i % cols, ri = i / cols;
      for (int dr = -2; dr <= 2; ++dr)
        for (int dc = -2; dc <= 2; ++dc) {
          const int c = ci + dc, r = ri + dr, j = r * cols + c;
          if (c < 0 || c >= cols || r < 0 || j < 0 || j >= N || j == i) continue;
          const Vec2 rel = pos(w, j) - pos(w, i);
          if (rel.norm() > kRange) continue;
          const double s = 0.03 * rel.norm() + 0.05;
          f.obs_world.push_back(w);
          f.obs_observer.push_back(i);
          f.obs_observed.push_back(j);
          f.obs_t.push_back(t - 0.5 * kPeriod);
          f.obs_z.push_back(rel(0) + s * n01(rng));
          f.obs_z.push_back(rel(1) + s * n01(rng));
          f.obs_R.insert(f.obs_R.end(), {s * s, 0.0, 0.0, s * s});
          f.comm_world.push_back(w);
          f.comm_receiver.push_back(i);
          f.comm_sender.push_back(j);
          f.comm_t.push_back(t - 0.3 * kPeriod);
          f.comm_v.push_back(kSpeed + 0.05 * n01(rng));
          f.comm_v.push_back(0.05 * n01(rng));
        }
    }
  const std::size_t total = static_cast<std::size_t>(B) * N;
  for (std::size_t a = 0; a < total; ++a) {
    f.imu_acc.push_back(0.1 * n01(rng));
    f.imu_acc.push_back(0.1 * n01(rng));
    f.vio_p.push_back(kSpeed * t + 0.05 * n01(rng));
    f.vio_p.push_back(0.05 * n01(rng));
    f.vio_v.push_back(kSpeed + 0.05 * n01(rng));
    f.vio_v.push_back(0.05 * n01(rng));
    f.vio_a.push_back(0.05 * n01(rng));
    f.vio_a.push_back(0.05 * n01(rng));
    f.vio_count.push_back(120);
    f.vio_age_sum.push_back(120.0 * 1.5);
    f.vio_ok.push_back(1);
    f.goal_L.push_back(1e5);
    f.goal_L.push_back(0.0);
    f.target_z.push_back(0.0);
    f.target_z.push_back(0.0);
    f.target_R.insert(f.target_R.end(), {1.0, 0.0, 0.0, 1.0});
    f.target_seen.push_back(0);
  }
  return f;
}

double cpu_seconds() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Result {
  double ns_per_uav;      ///< wall clock
  double cpu_ns_per_uav;  ///< CPU time of the process (all threads): the per-core cost
  double obs_per_uav;
  double nb_per_uav;
};

Result run(int B, int N, bool comm, int threads, int steps, bool spread) {
  std::mt19937_64 rng(7);
  constexpr int kFrames = 4;  // distinct noise draws, cycled
  std::vector<Frame> frames;
  for (int k = 0; k < kFrames; ++k) frames.push_back(make_frame(B, N, k, rng));
  if (!comm)  // a stack without communication refuses messages (the same draws either way)
    for (Frame& f : frames) {
      f.comm_world.clear();
      f.comm_receiver.clear();
      f.comm_sender.clear();
      f.comm_t.clear();
      f.comm_v.clear();
    }
  StackParams P;
  P.velocity.spread_covariance = spread;
  OnboardStack stack(B, N, P, comm, threads);
  StackOutput out;
  const std::size_t total = static_cast<std::size_t>(B) * N;
  out.v_cmd.resize(2 * total);
  out.heading_cmd.resize(total);
  out.p_est.resize(2 * total);
  out.v_est.resize(2 * total);
  out.lam.resize(total);
  out.n_neighbours.resize(total);
  const StackOutputView ov = out.view();
  const int warmup = 10;
  double elapsed = 0.0, cpu = 0.0;
  std::vector<Frame> shifted = frames;
  long nb = 0;
  for (int k = 0; k < warmup + steps; ++k) {
    // Re-stamp the cycled frame (outside the timed region).
    const double t = kPeriod * (k + 1);
    Frame& f = shifted[k % kFrames];
    for (double& s : f.obs_t) s = t - 0.5 * kPeriod;
    for (double& s : f.comm_t) s = t - 0.3 * kPeriod;
    f.t = t;
    const SensorFrameView view = f.view();
    const double c0 = cpu_seconds();
    const auto t0 = std::chrono::steady_clock::now();
    stack.step(view, ov);
    const auto t1 = std::chrono::steady_clock::now();
    const double c1 = cpu_seconds();
    benchmark::DoNotOptimize(out.v_cmd.data());
    if (k >= warmup) {
      elapsed += std::chrono::duration<double>(t1 - t0).count();
      cpu += c1 - c0;
      for (int n : out.n_neighbours) nb += n;
    }
  }
  const double periods = static_cast<double>(total) * steps;
  return {1e9 * elapsed / periods, 1e9 * cpu / periods,
          static_cast<double>(frames[0].obs_world.size()) / total,
          static_cast<double>(nb) / periods};
}

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // rows appear as they are measured
  int steps = 30, threads = 1;
  bool spread = true;
  for (int i = 1; i + 1 < argc; ++i) {
    if (std::strcmp(argv[i], "--steps") == 0)
      steps = std::atoi(argv[++i]);
    else if (std::strcmp(argv[i], "--threads") == 0)
      threads = std::atoi(argv[++i]);
    else if (std::strcmp(argv[i], "--spread") == 0)
      spread = std::atoi(argv[++i]) != 0;
  }
  std::printf(
      "bench_stack: full onboard stack, B x N = 6000 agents per step, %d steps, %d "
      "thread(s), Algorithm 1 spread_covariance = %d\n",
      steps, threads, spread ? 1 : 0);
  std::printf("%-6s %-6s %-5s %12s %12s %20s %8s %8s\n", "N", "B", "comm", "wall ns/UAV",
              "CPU ns/UAV", "UAV-periods/CPU-s", "obs/UAV", "|N|/UAV");
  for (bool comm : {true, false}) {
    double ns60 = 0.0, ns6000 = 0.0;
    for (int N : {6, 60, 600, 6000}) {
      const int B = 6000 / N;
      const Result r = run(B, N, comm, threads, steps, spread);
      std::printf("%-6d %-6d %-5s %12.1f %12.1f %20.0f %8.2f %8.2f\n", N, B, comm ? "on" : "off",
                  r.ns_per_uav, r.cpu_ns_per_uav, 1e9 / r.cpu_ns_per_uav, r.obs_per_uav,
                  r.nb_per_uav);
      if (N == 60) ns60 = r.cpu_ns_per_uav;
      if (N == 6000) ns6000 = r.cpu_ns_per_uav;
    }
    std::printf("  comm %s: CPU cost per UAV at N=6000 / N=60 = %.2f (goal <= 2)\n",
                comm ? "on" : "off", ns6000 / ns60);
  }
  std::printf("goal: >= 500000 UAV-periods per CPU-second (per core)\n");
  return 0;
}
