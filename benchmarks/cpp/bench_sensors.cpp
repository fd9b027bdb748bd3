// Cost of the C++ sensor suite alone (SensorSuite::sense: UVDAR, IMU, VIO, comm, target):
// wall time per UAV-period at B x N = 100 x 6 (the batched goal of issue 6) and 1 x 600,
// with and without communication, without Python (bench_sim.py, section 5, times the same
// suite through its binding).
//
// Scene: each world's agents on a square grid 13 m apart (the paper's d_des) with a fixed
// sub-metre jitter, flying at 3 m/s along x with a slowly turning heading; the suite's
// default parameters, radio range 60 m. Each row is the best of 5 runs of `--periods`
// periods (this host's speed varies up to 2x from minute to minute), after 5 warm-up periods.
// A fixed scene and seed: `valgrind --tool=callgrind bench_sensors --periods 20 --repeats 1
// --worlds 100 --agents 6 --comm 1` counts the instructions of one row's sense() calls.
// Usage: bench_sensors [--periods P] [--repeats R] [--worlds B --agents N --comm 0|1]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <utility>
#include <vector>

#include "swarmfly/sensors.hpp"

namespace {
using namespace swarmfly;

constexpr double kSpacing = 13.0, kSpeed = 3.0, kPeriod = 0.1;

/// The scene's truth (WorldBuffers) for B worlds of N agents, set period by period.
struct Scene : WorldBuffers {
  int B, N;
  Scene(int b, int n) : WorldBuffers(static_cast<std::size_t>(b * n)), B(b), N(n) { set(0); }
  /// The state at the end of period k (and at its start in the *_prev arrays).
  void set(int k) {
    const int cols = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(N))));
    for (int w = 0; w < B; ++w)
      for (int i = 0; i < N; ++i) {
        const std::size_t a = static_cast<std::size_t>(w * N + i);
        const double jx = 0.8 * std::sin(1.7 * i + 0.3 * w), jy = 0.8 * std::cos(2.3 * i + w);
        const double x = kSpacing * (i % cols) + jx, y = kSpacing * (i / cols) + jy;
        p_prev[2 * a] = x + kSpeed * kPeriod * k;
        p[2 * a] = p_prev[2 * a] + kSpeed * kPeriod;
        p_prev[2 * a + 1] = p[2 * a + 1] = y;
        v[2 * a] = v_send[2 * a] = kSpeed;
        v[2 * a + 1] = v_send[2 * a + 1] = 0.0;
        heading_prev[a] = 0.3 * std::sin(0.05 * k + i);
        heading[a] = 0.3 * std::sin(0.05 * (k + 1) + i);
      }
  }
  WorldView view(int k) const { return WorldBuffers::view(kPeriod * k, kPeriod * (k + 1)); }
};

struct Result {
  double us_per_uav;
  double rows_per_uav, msgs_per_uav;
};

Result run(int B, int N, bool comm, int periods, int repeats) {
  SensorParams sp;
  sp.comm.enabled = comm;
  sp.comm.max_range = 60.0;
  const auto bn = static_cast<std::size_t>(B * N);
  Scene scene(B, N);
  AgentOutputBuffers o(bn);
  double best = 1e300, rows = 0.0, msgs = 0.0;
  for (int r = 0; r < repeats; ++r) {
    SensorSuite s(B, N, sp, SensorSeeds::from_seed(7));
    constexpr int kWarmup = 5;
    double seconds = 0.0;
    rows = msgs = 0.0;
    for (int k = 0; k < kWarmup + periods; ++k) {
      scene.set(k);  // outside the timed region
      const auto t0 = std::chrono::steady_clock::now();
      s.sense(scene.view(k), o.out());
      const auto t1 = std::chrono::steady_clock::now();
      if (k < kWarmup) continue;
      seconds += std::chrono::duration<double>(t1 - t0).count();
      rows += static_cast<double>(s.uvdar().size());
      msgs += static_cast<double>(s.comm().size());
    }
    best = std::min(best, seconds);
  }
  const double uav_periods = static_cast<double>(bn) * periods;
  return {best * 1e6 / uav_periods, rows / uav_periods, msgs / uav_periods};
}

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  int periods = 40, repeats = 5, worlds = 0, agents = 0, comm_only = -1;
  for (int i = 1; i + 1 < argc; ++i) {
    if (std::strcmp(argv[i], "--periods") == 0)
      periods = std::max(1, std::atoi(argv[++i]));
    else if (std::strcmp(argv[i], "--repeats") == 0)
      repeats = std::max(1, std::atoi(argv[++i]));
    else if (std::strcmp(argv[i], "--worlds") == 0)
      worlds = std::max(1, std::atoi(argv[++i]));
    else if (std::strcmp(argv[i], "--agents") == 0)
      agents = std::max(1, std::atoi(argv[++i]));
    else if (std::strcmp(argv[i], "--comm") == 0)
      comm_only = std::atoi(argv[++i]) != 0 ? 1 : 0;
  }
  std::vector<std::pair<int, int>> sizes{{100, 6}, {1, 600}};
  if (worlds > 0 && agents > 0) sizes = {{worlds, agents}};
  std::printf("bench_sensors: SensorSuite::sense, %d periods, best of %d runs\n", periods, repeats);
  std::printf("%-5s %-6s %-5s %12s %14s %10s %10s\n", "B", "N", "comm", "us/UAV", "UAV-periods/s",
              "rows/UAV", "msgs/UAV");
  for (const auto& [B, N] : sizes)
    for (bool comm : {false, true}) {
      if (comm_only >= 0 && comm != (comm_only == 1)) continue;
      const Result r = run(B, N, comm, periods, repeats);
      std::printf("%-5d %-6d %-5s %12.3f %14.0f %10.2f %10.2f\n", B, N, comm ? "on" : "off",
                  r.us_per_uav, 1e6 / r.us_per_uav, r.rows_per_uav, r.msgs_per_uav);
    }
  return 0;
}
