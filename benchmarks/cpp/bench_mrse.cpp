// Per-agent cost of one 10 Hz period of the Enhanced MRSE (10 IMU updates, one neighbour
// update with 4 neighbours, one fusion step) against the neighbour bank's cost for the
// same 4 neighbours in the same run: the ratio says what the MRSE adds to a stack step.
#include <benchmark/benchmark.h>

#include <vector>

#include "swarmfly/fusion.hpp"
#include "swarmfly/mrse.hpp"
#include "swarmfly/neighbour_bank.hpp"

namespace {

using namespace swarmfly;

std::vector<NeighbourObservation> neighbours(double t) {
  std::vector<NeighbourObservation> obs(4);
  const Vec2 off[4] = {Vec2(13, 0), Vec2(-13, 0), Vec2(0, 13), Vec2(0, -13)};
  for (int i = 0; i < 4; ++i) {
    obs[i].id = i;
    obs[i].p = off[i] + Vec2(5.0 * t, 0.0);
    obs[i].v = Vec2(5.0, 0.0);
    obs[i].z = off[i];
    obs[i].R = Mat2::Identity() * 0.1;
  }
  return obs;
}

void BM_EnhancedMrsePeriod(benchmark::State& state) {
  EnhancedMrse f;
  AdaptiveFusion fusion;
  VioFrame vio;
  vio.count = 180;
  vio.age_sum = 360.0;
  double t = 0.0;
  for (auto _ : state) {
    f.predict(t, Vec2(5.0, 0.0));
    for (int k = 1; k <= 10; ++k)
      f.update_acceleration(t + 0.01 * k, Vec2::Zero(), Mat2::Identity() * 0.64);
    t += 0.1;
    f.update_neighbours(t, neighbours(t));
    vio.p = Vec2(5.0 * t, 0.0);
    benchmark::DoNotOptimize(fusion.step(0.1, vio, f.state()));
  }
}
BENCHMARK(BM_EnhancedMrsePeriod);

void BM_NeighbourBankPeriod(benchmark::State& state) {
  NeighbourBank bank;
  double t = 0.0;
  for (auto _ : state) {
    t += 0.1;
    bank.predict(t);
    for (const NeighbourObservation& o : neighbours(t))
      benchmark::DoNotOptimize(bank.update_position(o.id, t, o.p, o.R));
  }
}
BENCHMARK(BM_NeighbourBankPeriod);

}  // namespace

BENCHMARK_MAIN();
