// ns per neighbour-filter step (predict to the stamp + one correction), the hot path of
// the Data collector. Run: build/cpp/bench_filters (see `make bench`).
#include <benchmark/benchmark.h>

#include <random>

#include "swarmfly/neighbour_bank.hpp"

using namespace swarmfly;

static void BM_PredictUpdatePosition(benchmark::State& state) {
  Vec6 x = Vec6::Zero();
  Mat6 P = Mat6::Identity();
  const Vec6 q = Vec6::Constant(0.1);
  const Mat2 R = Mat2::Identity() * 0.25;
  Vec2 z(0.1, -0.2);
  for (auto _ : state) {
    predict(x, P, q, 0.1);
    const auto in = innovation(x, P, Observed::Position, z, R);
    correct(x, P, Observed::Position, in);
    z(0) += 1e-3;
    benchmark::DoNotOptimize(x.data());
    benchmark::DoNotOptimize(P.data());
  }
}
BENCHMARK(BM_PredictUpdatePosition);

static void BM_BankUpdate(benchmark::State& state) {
  const auto n_ids = static_cast<std::int64_t>(state.range(0));
  NeighbourFilterParams p;
  p.timeout = 1e12;
  NeighbourBank bank(p);
  const Mat2 R = Mat2::Identity() * 0.25;
  double t = 0.0;
  std::int64_t id = 0;
  for (auto _ : state) {
    t += 0.01;
    bank.update_position(id, t, Vec2(t, 0.0), R);
    id = (id + 1) % n_ids;
  }
}
BENCHMARK(BM_BankUpdate)->Arg(1)->Arg(8)->Arg(64);

BENCHMARK_MAIN();
