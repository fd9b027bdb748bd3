// Cost of one evaluation of the flocking law (neighbour selection + eq:control + heading) and
// of Algorithm 1's control-law part, at 3 and 6 neighbours: the unchecked allocation-free
// entries (flocking_command_unchecked, select_neighbours_unchecked, VelocityEstimator::step)
// beside the checked public ones and beside `legacy`, a verbatim copy of the implementation
// before the fast paths (commit be307f7), so the ratio is measured in the same run.
//
// Scene: the focal UAV at the origin, n neighbours on a ring of radius ~d_des with a fixed
// sub-metre jitter and small relative velocities, goal 200 m ahead (formation flight: nobody
// in the blind spot).
// Usage: bench_flocking [--benchmark_filter=...]; the ratios are printed at the end.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>
#include <string>
#include <vector>

#include "../../tests/cpp/flocking_legacy.hpp"
#include "swarmfly/flocking.hpp"
#include "swarmfly/velocity.hpp"

namespace swarmfly {

namespace {

std::vector<NeighbourEstimate> ring(int n) {
  std::vector<NeighbourEstimate> obs;
  for (int k = 0; k < n; ++k) {
    const double a = 2.0 * 3.14159265358979323846 * k / n + 0.05 * std::sin(3.1 * k);
    const double r = 13.0 + 0.6 * std::cos(1.7 * k);
    NeighbourEstimate e;
    e.id = k + 1;
    e.p = Vec2(r * std::cos(a), r * std::sin(a));
    e.v = Vec2(0.2 * std::sin(0.9 * k), 0.15 * std::cos(1.3 * k));
    e.p_cov = Mat2::Identity() * 0.3;
    obs.push_back(e);
  }
  return obs;
}

const Vec2 kGoal(200.0, 20.0);

void BM_command_legacy(benchmark::State& st) {
  const FlockingParams prm;
  const auto obs = ring(static_cast<int>(st.range(0)));
  for (auto _ : st) benchmark::DoNotOptimize(legacy::flocking_command(prm, obs, kGoal, false));
}
void BM_command_checked(benchmark::State& st) {
  const FlockingParams prm;
  const auto obs = ring(static_cast<int>(st.range(0)));
  for (auto _ : st) benchmark::DoNotOptimize(flocking_command(prm, obs, kGoal, false));
}
void BM_command_unchecked(benchmark::State& st) {
  const FlockingParams prm;
  const auto obs = ring(static_cast<int>(st.range(0)));
  FlockingWorkspace ws;
  FlockingOutput out;
  for (auto _ : st) {
    flocking_command_unchecked(prm, obs, kGoal, false, ws, out);
    benchmark::DoNotOptimize(out.v_d);
  }
}
void BM_select_legacy(benchmark::State& st) {
  const FlockingParams prm;
  const auto obs = ring(static_cast<int>(st.range(0)));
  for (auto _ : st) benchmark::DoNotOptimize(legacy::select_neighbours(prm, obs));
}
void BM_select_unchecked(benchmark::State& st) {
  const FlockingParams prm;
  const auto obs = ring(static_cast<int>(st.range(0)));
  FlockingWorkspace ws;
  std::vector<int> sel;
  for (auto _ : st) {
    select_neighbours_unchecked(prm, obs, ws, sel);
    benchmark::DoNotOptimize(sel.data());
  }
}
// Algorithm 1's control-law part for every oUAV: N^f, then get_nbhd + the law from each view.
void BM_alg1_legacy(benchmark::State& st) {
  const FlockingParams prm;
  const auto obs = ring(static_cast<int>(st.range(0)));
  for (auto _ : st) {
    const std::vector<int> nf = legacy::select_neighbours(prm, obs);
    for (std::size_t i = 0; i < obs.size(); ++i) {
      const auto nb = legacy::neighbourhood_of(prm, obs, nf, i);
      benchmark::DoNotOptimize(legacy::flocking_command(prm, nb, kGoal - obs[i].p, false));
    }
  }
}
// The whole Algorithm 1 step (law part + eq:ve bookkeeping), fast path: with its input checks
// (`step`) or through the unchecked entry the onboard stack uses (its obs come from its bank).
// t += 0.1 drifts off dt_model by rounding: the general step length (eq:ve's pow) is used.
template <bool kChecked>
void alg1_step(benchmark::State& st) {
  VelocityEstimatorParams vp;
  const auto obs = ring(static_cast<int>(st.range(0)));
  VelocityEstimator est(vp);
  double t = 0.0;
  std::vector<Mat2> vc(obs.size(), Mat2::Identity());
  for (auto _ : st) {
    t += 0.1;
    if constexpr (kChecked)
      benchmark::DoNotOptimize(est.step(t, obs, Vec2(5.0, 0.0), kGoal, false, &vc));
    else
      benchmark::DoNotOptimize(
          est.step_unchecked(t, obs, Vec2(5.0, 0.0), kGoal, false, &vc).data());
  }
}
void BM_alg1_step(benchmark::State& st) {
  alg1_step<true>(st);
}
void BM_alg1_step_unchecked(benchmark::State& st) {
  alg1_step<false>(st);
}

BENCHMARK(BM_select_legacy)->Arg(3)->Arg(6);
BENCHMARK(BM_select_unchecked)->Arg(3)->Arg(6);
BENCHMARK(BM_command_legacy)->Arg(3)->Arg(6);
BENCHMARK(BM_command_checked)->Arg(3)->Arg(6);
BENCHMARK(BM_command_unchecked)->Arg(3)->Arg(6);
BENCHMARK(BM_alg1_legacy)->Arg(3)->Arg(6);
BENCHMARK(BM_alg1_step)->Arg(3)->Arg(6);
BENCHMARK(BM_alg1_step_unchecked)->Arg(3)->Arg(6);

// Console output plus the CPU time of every run, for the ratios printed at the end.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  std::map<std::string, double> cpu_ns;
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs)
      cpu_ns[r.benchmark_name()] =
          r.GetAdjustedCPUTime() * (r.time_unit == benchmark::kNanosecond    ? 1.0
                                    : r.time_unit == benchmark::kMicrosecond ? 1e3
                                    : r.time_unit == benchmark::kMillisecond ? 1e6
                                                                             : 1e9);
    ConsoleReporter::ReportRuns(runs);
  }
};

}  // namespace
}  // namespace swarmfly

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  swarmfly::RatioReporter rep;
  benchmark::RunSpecifiedBenchmarks(&rep);
  const char* pairs[][2] = {{"BM_select_legacy", "BM_select_unchecked"},
                            {"BM_command_legacy", "BM_command_checked"},
                            {"BM_command_legacy", "BM_command_unchecked"},
                            {"BM_alg1_legacy", "BM_alg1_step"},
                            {"BM_alg1_legacy", "BM_alg1_step_unchecked"}};
  std::printf("\nCPU time ratios (legacy / new, same run):\n");
  for (const auto& pr : pairs)
    for (const char* n : {"/3", "/6"}) {
      const auto a = rep.cpu_ns.find(std::string(pr[0]) + n);
      const auto b = rep.cpu_ns.find(std::string(pr[1]) + n);
      if (a == rep.cpu_ns.end() || b == rep.cpu_ns.end()) continue;
      std::printf("  %-22s %-24s %9.1f ns / %8.1f ns = %5.2fx\n", (pr[0] + std::string(n)).c_str(),
                  (pr[1] + std::string(n)).c_str(), a->second, b->second, a->second / b->second);
    }
  return 0;
}
