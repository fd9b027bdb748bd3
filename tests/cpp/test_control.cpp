// Tests of the flocking law (flocking.hpp) and the Vásárhelyi baseline (vasarhelyi.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "swarmfly/flocking.hpp"
#include "swarmfly/vasarhelyi.hpp"

namespace swarmfly {
namespace {

constexpr double kPi = 3.14159265358979323846;

NeighbourEstimate est(double x, double y, double vx = 0.0, double vy = 0.0) {
  NeighbourEstimate e;
  e.p = Vec2(x, y);
  e.v = Vec2(vx, vy);
  return e;
}

// Neighbourhood of agent k of a triangular lattice (spacing d, rows x cols patch).
std::vector<NeighbourEstimate> lattice_view(int rows, int cols, double d, int k) {
  std::vector<Vec2> x;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) x.emplace_back(d * (c + 0.5 * r), d * r * std::sqrt(3.0) / 2);
  std::vector<NeighbourEstimate> obs;
  for (int j = 0; j < static_cast<int>(x.size()); ++j)
    if (j != k) obs.push_back(est(x[j].x() - x[k].x(), x[j].y() - x[k].y()));
  return obs;
}

TEST(Flocking, LatticeIsEquilibrium) {
  const FlockingParams prm;
  const int rows = 5, cols = 6;
  for (int k = 0; k < rows * cols; ++k) {
    const auto obs = lattice_view(rows, cols, prm.d_des, k);
    const FlockingOutput out = flocking_command(prm, obs, Vec2(300.0, 40.0), false);
    EXPECT_LT(out.r_d.norm(), 1e-9) << "agent " << k;
    EXPECT_LT(out.r_d_dot.norm(), 1e-9) << "agent " << k;
    for (int s : out.selected) EXPECT_NEAR(obs[s].p.norm(), prm.d_des, 1e-9);
    const int r = k / cols, c = k % cols;
    if (r > 0 && r < rows - 1 && c > 0 && c < cols - 1) {
      EXPECT_EQ(out.selected.size(), 6u);
    }
  }
}

TEST(Flocking, GroupSpeedExactValues) {
  FlockingParams prm;
  prm.v_D = 5.0;
  prm.d_min = 8.0;
  prm.d_max = 30.0;
  EXPECT_EQ(group_speed(prm, 0.0), 0.0);
  EXPECT_EQ(group_speed(prm, 8.0), 0.0);
  EXPECT_DOUBLE_EQ(group_speed(prm, 19.0), 2.5);
  EXPECT_DOUBLE_EQ(group_speed(prm, 30.0), 5.0);
  EXPECT_EQ(group_speed(prm, 31.0), 5.0);
  EXPECT_EQ(group_speed(prm, 1e9), 5.0);
}

TEST(Flocking, WeightsSumToOneAndFallWithAngle) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> ang(-3 * kPi, 3 * kPi);
  for (int form = 0; form < 2; ++form) {
    FlockingParams prm;
    prm.weight_form = static_cast<WeightForm>(form);
    for (int trial = 0; trial < 500; ++trial) {
      std::vector<double> phi(1 + trial % 7);
      for (double& p : phi) p = ang(rng);
      const double psi = ang(rng);
      const auto w = neighbour_weights(prm, phi, psi);
      double sum = 0.0;
      for (double x : w) sum += x;
      EXPECT_NEAR(sum, 1.0, 1e-12);
      for (std::size_t i = 0; i < phi.size(); ++i)
        for (std::size_t j = 0; j < phi.size(); ++j) {
          const double ti = std::abs(wrap_angle(phi[i] - psi));
          const double tj = std::abs(wrap_angle(phi[j] - psi));
          if (ti > tj + 1e-9) {
            EXPECT_LT(w[i], w[j]);
          }
        }
    }
  }
  // A custom weight function (C++ hook) replaces the built-in form.
  FlockingParams prm;
  prm.weight_function = [](double theta) { return 2.0 - theta / kPi; };
  const auto w = neighbour_weights(prm, {0.0, kPi}, 0.0);
  EXPECT_NEAR(w[0], 2.0 / 3.0, 1e-15);
  prm.weight_function = [](double) { return -1.0; };
  EXPECT_THROW(neighbour_weights(prm, {0.0}, 0.0), std::invalid_argument);
}

TEST(Flocking, MirrorSymmetricNeighbourhoodGivesSymmetricCommand) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> x(-25.0, 25.0), y(1.0, 25.0), vel(-2.0, 2.0);
  const FlockingParams prm;
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<NeighbourEstimate> obs;
    for (int i = 0; i < 1 + trial % 3; ++i) {
      const double a = x(rng), b = y(rng), va = vel(rng), vb = vel(rng);
      obs.push_back(est(a, b, va, vb));
      obs.push_back(est(a, -b, va, -vb));
    }
    const FlockingOutput out = flocking_command(prm, obs, Vec2(x(rng) * 8.0, 0.0), false);
    EXPECT_NEAR(out.v_d.y(), 0.0, 1e-9);
  }
}

TEST(Flocking, EmptyNeighbourhoodIsPureGroupVelocity) {
  const FlockingParams prm;
  const Vec2 goal(-60.0, 80.0);
  const FlockingOutput out = flocking_command(prm, {}, goal, false);
  EXPECT_TRUE(out.selected.empty());
  EXPECT_LT((out.v_d - prm.v_D * goal.normalized()).norm(), 1e-12);
  EXPECT_NEAR(out.psi, std::atan2(80.0, -60.0), 1e-12);
}

TEST(Flocking, TargetInsideDminIsNotApproached) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> pos(-30.0, 30.0), vel(-4.0, 4.0), ang(-kPi, kPi);
  const FlockingParams prm;
  for (int trial = 0; trial < 500; ++trial) {
    std::vector<NeighbourEstimate> obs;
    for (int i = 0; i < trial % 6; ++i) obs.push_back(est(pos(rng), pos(rng), vel(rng), vel(rng)));
    const double a = ang(rng);
    const Vec2 u(std::cos(a), std::sin(a));
    const Vec2 target = (0.5 + (prm.d_min - 0.5) * (trial % 10) / 10.0) * u;
    const FlockingOutput out = flocking_command(prm, obs, target, true);
    EXPECT_TRUE(out.target_in_n);
    EXPECT_LE(out.v_d.dot(u), 1e-12);
    EXPECT_GT(out.target_weight, 0.0);
  }
}

TEST(Flocking, LimitsHold) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> pos(-30.0, 30.0), vel(-8.0, 8.0);
  FlockingParams prm;
  prm.kp = 3.0;
  prm.kv = 2.0;
  prm.v_max = 6.0;
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<NeighbourEstimate> obs;
    for (int i = 0; i < 1 + trial % 6; ++i)
      obs.push_back(est(pos(rng), pos(rng), vel(rng), vel(rng)));
    const FlockingOutput out = flocking_command(prm, obs, Vec2(pos(rng), pos(rng)) * 5.0, false);
    EXPECT_LE(out.v_d.norm(), prm.v_max * (1 + 1e-12));
    const Vec2 prev(vel(rng), vel(rng));
    const Vec2 lim = limit_acceleration(prm, prev, out.v_d, 0.1);
    EXPECT_LE((lim - prev).norm(), prm.a_max * 0.1 * (1 + 1e-12));
  }
}

TEST(Flocking, EmergencySeparationPushesAway) {
  FlockingParams on, off;
  off.safety_distance = 0.0;
  const std::vector<NeighbourEstimate> obs{est(3.0, 4.0), est(-13.0, 0.0)};
  const FlockingOutput a = flocking_command(on, obs, Vec2(20.0, 0.0), false);
  const FlockingOutput b = flocking_command(off, obs, Vec2(20.0, 0.0), false);
  EXPECT_TRUE(a.safety_active);
  EXPECT_FALSE(b.safety_active);
  const Vec2 push = -on.safety_gain * (on.safety_distance - 5.0) * Vec2(0.6, 0.8);
  EXPECT_LT((a.v_d - b.v_d - push).norm(), 1e-12);
}

TEST(Flocking, SelectionDropsShadowedUncertainAndFar) {
  FlockingParams prm;
  std::vector<NeighbourEstimate> obs{est(12, 0),  est(25, 0.5), est(0, 13),
                                     est(-14, 0), est(0, -11),  est(40, 0)};
  obs[3].p_cov = Mat2::Identity() * 25.0;  // sigma 5 m > max_position_sigma
  EXPECT_EQ(select_neighbours(prm, obs), (std::vector<int>{4, 0, 2}));
  prm.k_neighbours = 1;
  EXPECT_EQ(select_neighbours(prm, obs), (std::vector<int>{4}));
}

TEST(Flocking, HeadingClearsBlindSpot) {
  const double half = (20.0 + 5.0) * kPi / 180.0;
  // Neighbour straight behind Psi: the heading turns by exactly the half blind spot + margin.
  const double h = blind_spot_heading(0.0, {kPi}, 320.0, 5.0);
  EXPECT_NEAR(std::abs(h), half, 1e-12);
  // Nothing behind: heading = preferred.
  EXPECT_NEAR(blind_spot_heading(0.3, {0.5, 1.0}, 320.0, 5.0), 0.3, 1e-15);
  // Full FOV: no blind spot.
  EXPECT_NEAR(blind_spot_heading(0.3, {0.3 + kPi}, 360.0, 0.0), 0.3, 1e-15);
}

TEST(Flocking, BadInputThrows) {
  FlockingParams prm;
  prm.kp = -1.0;
  EXPECT_THROW(prm.validate(), std::invalid_argument);
  prm = FlockingParams();
  prm.d_min = prm.d_max;
  EXPECT_THROW(prm.validate(), std::invalid_argument);
  prm = FlockingParams();
  prm.fov_deg = 0.0;
  EXPECT_THROW(prm.validate(), std::invalid_argument);
  prm = FlockingParams();
  prm.v_D = prm.v_max + 0.5;  // above the limit the command is clipped to: never flown
  EXPECT_THROW(prm.validate(), std::invalid_argument);
  prm.v_D = prm.v_max;
  EXPECT_NO_THROW(prm.validate());
  prm = FlockingParams();
  std::vector<NeighbourEstimate> obs{est(std::nan(""), 0.0)};
  EXPECT_THROW(flocking_command(prm, obs, Vec2(1, 0), false), std::invalid_argument);
  obs = {est(10, 0)};
  obs[0].p_cov << 1.0, 0.0, 0.0, -1.0;
  EXPECT_THROW(flocking_command(prm, obs, Vec2(1, 0), false), std::invalid_argument);
  EXPECT_THROW(flocking_command(prm, {}, Vec2(std::nan(""), 0), false), std::invalid_argument);
  EXPECT_THROW(limit_acceleration(prm, Vec2::Zero(), Vec2::Ones(), -0.1), std::invalid_argument);
  VasarhelyiParams vp;
  vp.d_min = 100.0;
  EXPECT_THROW(vp.validate(), std::invalid_argument);
}

// A finite input whose squared norm overflows (|x| > ~1.3e154) is refused, naming the field:
// the goal term used to vanish silently. Just inside the bound the goal still steers.
TEST(Flocking, RefusesMagnitudesASquaredNormCannotCarry) {
  const FlockingParams prm;
  auto message = [&](const std::vector<NeighbourEstimate>& obs, const Vec2& goal) {
    try {
      flocking_command(prm, obs, goal, false);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(message({}, Vec2(1e155, 0.0)).rfind("goal_rel: must be finite and at most 1e150", 0),
            0u);
  EXPECT_EQ(message({est(10, 0, 1e200, 0)}, Vec2(1, 0)).rfind("obs[0].v: must be finite", 0), 0u);
  EXPECT_EQ(message({est(-1e300, 0)}, Vec2(1, 0)).rfind("obs[0].p: must be finite", 0), 0u);
  const FlockingOutput far = flocking_command(prm, {}, Vec2(1e149, 0.0), false);
  EXPECT_GT(far.v_d.x(), 0.0);
  EXPECT_NEAR(far.v_d.y(), 0.0, 1e-12);
  EXPECT_THROW(limit_acceleration(prm, Vec2::Zero(), Vec2(1e160, 0.0), 0.1), std::invalid_argument);
}

TEST(Flocking, ClipSpeedCutsACommandWhoseSquareOverflows) {
  // v_max long and in v's direction, as for a command whose square is finite; kp * d_des =
  // 1e200 had been cut by v_max / inf to zero.
  for (const Vec2& v0 : {Vec2(3e200, -4e200), Vec2(-1e300, 2e299), Vec2(3.0, 4.0)}) {
    Vec2 v = v0;
    EXPECT_TRUE(clip_speed(v, 2.0));
    EXPECT_NEAR(v.norm(), 2.0, 1e-15);
    const Vec2 u = v0 / v0.cwiseAbs().maxCoeff();
    EXPECT_NEAR(v.x() * u.y() - v.y() * u.x(), 0.0, 1e-15);  // parallel
    EXPECT_GT(v.dot(u), 0.0);                                // and not reversed
  }
  Vec2 slow(1.0, -1.0);
  EXPECT_FALSE(clip_speed(slow, 2.0));
  EXPECT_EQ(slow, Vec2(1.0, -1.0));
  FlockingParams prm;
  prm.kp = 1e100;
  prm.d_des = 1e100;
  const FlockingOutput out =
      flocking_command(prm, {est(3, 1), est(-2, 4), est(8, -6)}, Vec2(100, 5), false);
  EXPECT_NEAR(out.v_d.norm(), prm.v_max, 1e-12);
  VasarhelyiParams vp;
  vp.p_rep = 1e100;
  vp.r0_rep = 1e100;
  EXPECT_NEAR(vasarhelyi_limit(vp, Vec2(1e200, 1e200)).norm(), vp.v_max, 1e-12);
}

TEST(Vasarhelyi, TermsAndBrakingCurve) {
  EXPECT_EQ(braking_curve(-1.0, 4.16, 3.2), 0.0);
  EXPECT_DOUBLE_EQ(braking_curve(0.1, 4.16, 3.2), 0.32);
  EXPECT_DOUBLE_EQ(braking_curve(2.0, 4.16, 3.2), std::sqrt(2 * 4.16 * 2.0 - 4.16 * 4.16 / 10.24));
  VasarhelyiParams prm;
  // One agent 10 m ahead at rest relative to us, goal far behind it: repulsion p_rep (r0 - r).
  const auto out = vasarhelyi_command(prm, {est(10, 0)}, Vec2(-500, 0), Vec2::Zero());
  EXPECT_NEAR(out.r_d.x(), -prm.p_rep * (prm.r0_rep - 10.0), 1e-12);
  EXPECT_NEAR(out.v_d.x(), -prm.v_flock - prm.p_rep * (prm.r0_rep - 10.0), 1e-12);
  // Alignment: relative speed 3 m/s beyond the slack v_frict (close agents, D = 0).
  const auto al = vasarhelyi_command(prm, {est(30, 0, 0, 3)}, Vec2(500, 0), Vec2::Zero());
  EXPECT_NEAR(al.r_d_dot.y(), prm.C_frict * (3.0 - prm.v_frict), 1e-12);
  EXPECT_LE(al.v_d.norm(), prm.v_max);
}

}  // namespace
}  // namespace swarmfly
