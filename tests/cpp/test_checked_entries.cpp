// The checked C++ entry points refuse what a sanitizer and fuzz audit found they had misused:
// each case had read out of bounds, overflowed, or returned NaN / inf from finite input.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "swarmfly/check.hpp"
#include "swarmfly/dynamics.hpp"
#include "swarmfly/flocking.hpp"
#include "swarmfly/mrse.hpp"
#include "swarmfly/neighbour_bank.hpp"
#include "swarmfly/sensors.hpp"
#include "swarmfly/vasarhelyi.hpp"
#include "swarmfly/velocity.hpp"

using namespace swarmfly;

namespace {

// The message of the std::invalid_argument f throws (fails the test when it throws none).
template <class F>
std::string refusal(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  ADD_FAILURE() << "no std::invalid_argument";
  return "";
}

bool starts_with(const std::string& s, const std::string& prefix) {
  return s.rfind(prefix, 0) == 0;
}

}  // namespace

TEST(CheckedEntries, BankUpdateTakesPositionOrVelocityRowsAndBoundedZ) {
  NeighbourBank bank;
  bank.update_position(1, 0.0, Vec2(1.0, 2.0), Mat2::Identity());
  // An Observed cast from 5 had read past the track (ASan), 1 and 3 updated the wrong rows.
  for (int rows : {1, 3, 4, 5})
    EXPECT_TRUE(starts_with(refusal([&] {
                              bank.update(1, 0.1, static_cast<Observed>(rows), Vec2::Zero(),
                                          Mat2::Identity());
                            }),
                            "rows: "))
        << rows;
  // z = 1e300 had been applied with an inf NIS.
  EXPECT_TRUE(starts_with(
      refusal([&] { bank.update_position(1, 0.2, Vec2(1e300, 0.0), Mat2::Identity()); }), "z: "));
  EXPECT_EQ(bank.update_position(1, 0.2, Vec2(1e149, 0.0), Mat2::Identity()).status,
            UpdateStatus::Gated);  // the bound itself passes, and the gate takes it
}

TEST(CheckedEntries, AlgorithmOnesViewNamesAnIndexOutsideObs) {
  std::vector<NeighbourEstimate> obs(2);
  obs[0].id = 1;
  obs[0].p = Vec2(10.0, 0.0);
  obs[1].id = 2;
  obs[1].p = Vec2(0.0, 10.0);
  const VelocityEstimatorParams prm;
  EXPECT_THROW(VelocityEstimator::neighbourhood_of(prm, obs, {}, 5, Vec2::Zero()),
               std::out_of_range);
  EXPECT_THROW(
      VelocityEstimator::desired_velocity(prm, obs, {}, 2, Vec2::Zero(), Vec2(50, 0), false),
      std::out_of_range);
  EXPECT_EQ(VelocityEstimator::neighbourhood_of(prm, obs, {}, 1, Vec2::Zero()).size(), 1u);
}

TEST(CheckedEntries, CellGridTakesFarAgentsAndRefusesNonFiniteOnes) {
  // One agent 1e21 m away had overflowed the grid's int64 cell count (length_error / UB).
  const int n = 49;
  std::vector<double> p(2 * n), v(2 * n, 0.0);
  for (int i = 0; i < n; ++i) {
    p[2 * i] = 10.0 * (i % 7);
    p[2 * i + 1] = 10.0 * (i / 7);
  }
  p[0] = -1e21;
  PairSearch search;
  std::vector<std::int32_t> pi, pj;
  search.run(p.data(), n, 12.0, pi, pj);
  // every pair found is within the radius, and the lattice's 84 edges of 10 m are all there
  // but those of the far agent (2 of them), each pair in both orders
  for (std::size_t k = 0; k < pi.size(); ++k)
    EXPECT_LE(std::hypot(p[2 * pi[k]] - p[2 * pj[k]], p[2 * pi[k] + 1] - p[2 * pj[k] + 1]), 12.0);
  EXPECT_EQ(pi.size(), 2u * (84u - 2u));
  std::vector<double> goal = {0.0, 0.0};
  std::vector<double> q = p;
  vasarhelyi_rollout(VasarhelyiParams{}, 1, n, q.data(), v.data(), goal.data(), 1, 0.1, 0.5);
  for (double x : q) EXPECT_TRUE(std::isfinite(x));
  p[3] = std::numeric_limits<double>::quiet_NaN();  // had doubled the cell for ever
  EXPECT_TRUE(starts_with(refusal([&] { search.run(p.data(), n, 12.0, pi, pj); }), "p: "));
}

TEST(CheckedEntries, MrseInitialCovarianceIsBoundedAsItsParams) {
  // P0 = 1e300 I had predicted to inf and then updated the state to NaN, "applied".
  EnhancedMrse f;
  EXPECT_TRUE(
      starts_with(refusal([&] { f.reset(0.0, Vec6::Zero(), 1e300 * Mat6::Identity()); }), "P0: "));
  VelocityMrse g;
  EXPECT_TRUE(
      starts_with(refusal([&] { g.reset(0.0, Vec6::Zero(), 1e31 * Mat6::Identity()); }), "P0: "));
  f.reset(0.0, Vec6::Zero(), 1e30 * Mat6::Identity());  // the bound itself passes
}

TEST(CheckedEntries, ACovarianceWithASubnormalDeterminantIsNotPositiveDefinite) {
  // R = 1e-155 I (determinant 1e-310, subnormal) had passed and inverted to a NaN fix.
  EXPECT_TRUE(starts_with(refusal([] { check_covariance2("R", 1e-155 * Mat2::Identity()); }),
                          "R: must be positive definite"));
  check_covariance2("R", 1e-150 * Mat2::Identity());  // determinant 1e-300: normal
  NeighbourObservation o;
  o.p = Vec2(5.0, 5.0);
  o.z = Vec2(4.0, 4.0);
  o.R = 1e-150 * Mat2::Identity();
  const auto fix = self_position_from_neighbours({o});
  ASSERT_TRUE(fix.has_value());
  EXPECT_TRUE(fix->z.allFinite() && fix->R.allFinite());
}

TEST(CheckedEntries, DynamicsStepValidatesItsParamsAndPeriod) {
  double p[2] = {0, 0}, v[2] = {0, 0}, u[2] = {0, 0}, gust[2] = {0, 0}, h[1] = {0}, acc[2];
  const double v_cmd[2] = {1, 0}, heading_cmd[1] = {0}, tau[1] = {0.5};
  const DynamicsState s{p, v, u, gust, h, acc};
  DynamicsParams prm;
  prm.gust_tau = -1.0;  // had flown to NaN
  EXPECT_TRUE(
      starts_with(refusal([&] { step_dynamics(prm, 1, 0.1, v_cmd, heading_cmd, tau, nullptr, s); }),
                  "dynamics.gust_tau"));
  prm = DynamicsParams{};
  EXPECT_TRUE(starts_with(
      refusal([&] { step_dynamics(prm, 1, 1e308, v_cmd, heading_cmd, tau, nullptr, s); }), "dt: "));
}

TEST(CheckedEntries, SensingRefusesNonFiniteTruthNamingTheArray) {
  const int N = 3;
  SensorSuite suite(1, N, SensorParams{}, SensorSeeds::from_seed(1));
  WorldBuffers tr(N);
  tr.p = {0, 0, 10, 0, 0, 10};
  tr.p_prev = tr.p;
  AgentOutputBuffers o(N);
  const auto sense = [&] { suite.sense(tr.view(0.0, 0.1), o.out()); };
  sense();  // finite truth senses
  const double nan = std::numeric_limits<double>::quiet_NaN();
  tr.heading[1] = nan;  // had dropped agent 1's rows in silence
  EXPECT_TRUE(starts_with(refusal(sense), "heading: "));
  tr.heading[1] = 0.0;
  tr.v_send[4] = nan;  // had become a NaN message payload
  EXPECT_TRUE(starts_with(refusal(sense), "v_send: "));
  tr.v_send[4] = 0.0;
  tr.acc_mean[0] = std::numeric_limits<double>::infinity();  // had given an inf IMU output
  EXPECT_TRUE(starts_with(refusal(sense), "acc_mean: "));
}

TEST(CheckedEntries, FlockingHelpersValidateParamsAndArguments) {
  FlockingParams prm;
  prm.weight_kappa = -5.0;  // weights that rose with theta
  EXPECT_TRUE(starts_with(refusal([&] {
                            neighbour_weights(prm, {0.1, 2.0}, 0.0);
                          }),
                          "weight_kappa"));
  prm = FlockingParams{};
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(starts_with(refusal([&] { neighbour_weights(prm, {nan}, 0.0); }), "phi: "));
  EXPECT_TRUE(starts_with(refusal([&] { group_speed(prm, nan); }), "r: "));
  EXPECT_TRUE(starts_with(refusal([&] { blind_spot_heading(0.0, {3.0}, nan, 5.0); }), "fov_deg: "));
  EXPECT_TRUE(starts_with(refusal([&] { blind_spot_heading(0.0, {3.0}, 320.0, INFINITY); }),
                          "margin_deg: "));
  const std::vector<double> w = neighbour_weights(prm, {0.1, 2.0}, 0.0);
  EXPECT_GT(w[0], w[1]);
}

TEST(CheckedEntries, AGateProbabilityOfOneIsNoGate) {
  // 1 is how a scenario file writes "off" (TOML has no null); the core had refused it.
  NeighbourFilterParams p;
  p.gate_probability = 1.0;
  NeighbourBank bank(p);
  bank.update_position(1, 0.0, Vec2(0.0, 0.0), Mat2::Identity());
  const UpdateResult r = bank.update_position(1, 0.1, Vec2(1e6, 0.0), Mat2::Identity());
  EXPECT_EQ(r.status, UpdateStatus::Applied);  // an outlier no gate would pass, applied
  p.gate_probability = 1.5;
  EXPECT_TRUE(starts_with(refusal([&] { NeighbourBank b(p); }), "gate_probability: "));
  EnhancedMrseParams m;
  m.gate_probability = 1.0;
  EnhancedMrse f(m);
}
