// The unchecked, allocation-free entries of the flocking law (flocking_command_unchecked,
// select_neighbours_unchecked) and Algorithm 1 on them (VelocityEstimator::step) give the very
// results of the implementation before the fast paths (tests/cpp/flocking_legacy.hpp, a
// verbatim copy) and of the checked public entries, bit for bit, on randomised scenes: ties in
// distance, shadowed (Gabriel) and uncertain tracks, neighbours in the blind spot, targets
// inside d_min, both weight forms, with workspaces and outputs reused across scenes.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "flocking_legacy.hpp"
#include "swarmfly/flocking.hpp"
#include "swarmfly/velocity.hpp"

namespace swarmfly {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A random surroundings O: up to 9 UAVs within ~35 m; some pairs at exactly equal distance
// (a point and its mirror image or rotation by a multiple of 60 deg), some behind the group
// heading, some uncertain, some at the same place as the focal UAV.
std::vector<NeighbourEstimate> random_scene(std::mt19937_64& rng, int m) {
  std::uniform_real_distribution<double> u(-1.0, 1.0), r(2.0, 35.0), ang(-kPi, kPi);
  std::vector<NeighbourEstimate> obs;
  for (int k = 0; k < m; ++k) {
    NeighbourEstimate e;
    e.id = 100 + k;
    const int kind = static_cast<int>(rng() % 10);
    if (kind == 0 && !obs.empty()) {
      const Vec2 q = obs.back().p;  // mirror of the previous one: a distance tie
      e.p = Vec2(q.x(), -q.y());
    } else if (kind == 1 && !obs.empty()) {
      const Vec2 q = obs.back().p;  // rotated by 60 deg: a distance tie (to rounding)
      const double c = 0.5, s = std::sqrt(3.0) / 2.0;
      e.p = Vec2(c * q.x() - s * q.y(), s * q.x() + c * q.y());
    } else if (kind == 2) {
      e.p = Vec2(13.0 * std::cos(kPi * k / 3.0), 13.0 * std::sin(kPi * k / 3.0));  // lattice
    } else if (kind == 3 && k == 0) {
      e.p = Vec2::Zero();  // no usable bearing
    } else {
      const double a = ang(rng), d = r(rng);
      e.p = Vec2(d * std::cos(a), d * std::sin(a));
    }
    e.v = Vec2(3.0 * u(rng), 3.0 * u(rng));
    const double s2 = (rng() % 7 == 0) ? 25.0 : 0.5 * (1.0 + u(rng));
    const double c = 0.3 * s2 * u(rng);
    e.p_cov << s2, c, c, s2;
    obs.push_back(e);
  }
  return obs;
}

FlockingParams random_params(std::mt19937_64& rng) {
  FlockingParams prm;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  prm.k_neighbours = 1 + static_cast<int>(rng() % 7);
  prm.gabriel = rng() % 3 != 0;
  prm.weight_form = (rng() % 2) ? WeightForm::Linear : WeightForm::VonMises;
  prm.heading_radius = (rng() % 3 == 0) ? 40.0 : 30.0;  // also beyond perception_radius
  prm.perception_radius = 25.0 + 10.0 * u(rng);
  prm.fov_deg = (rng() % 4 == 0) ? 200.0 : 320.0;  // a wide blind spot: the full search
  prm.min_angular_separation_deg = 5.0 + 25.0 * u(rng);
  prm.triangle_angle_deg = 60.0 + 60.0 * u(rng);
  return prm;
}

Vec2 random_goal(std::mt19937_64& rng, bool target) {
  std::uniform_real_distribution<double> ang(-kPi, kPi), near(0.5, 12.0), far(5.0, 300.0);
  const double a = ang(rng), d = target && rng() % 2 ? near(rng) : far(rng);
  return Vec2(d * std::cos(a), d * std::sin(a));
}

void expect_same(const FlockingOutput& a, const FlockingOutput& b, int trial) {
  // Bit for bit: the fast path does the same floating-point operations in the same order.
  EXPECT_EQ(a.selected, b.selected) << "trial " << trial;
  EXPECT_EQ(a.v_d, b.v_d) << "trial " << trial;
  EXPECT_EQ(a.heading, b.heading) << "trial " << trial;
  EXPECT_EQ(a.psi, b.psi) << "trial " << trial;
  EXPECT_EQ(a.r_d, b.r_d) << "trial " << trial;
  EXPECT_EQ(a.r_d_dot, b.r_d_dot) << "trial " << trial;
  EXPECT_EQ(a.weights, b.weights) << "trial " << trial;
  EXPECT_EQ(a.rules, b.rules) << "trial " << trial;
  EXPECT_EQ(a.target_weight, b.target_weight) << "trial " << trial;
  EXPECT_EQ(a.v_g, b.v_g) << "trial " << trial;
  EXPECT_EQ(a.target_in_n, b.target_in_n) << "trial " << trial;
  EXPECT_EQ(a.speed_limited, b.speed_limited) << "trial " << trial;
  EXPECT_EQ(a.safety_active, b.safety_active) << "trial " << trial;
}

TEST(FlockingFast, UncheckedEqualsLegacyAndChecked) {
  std::mt19937_64 rng(2024);
  FlockingWorkspace ws;  // reused across scenes of every size, as the stack does
  FlockingOutput fast;
  std::vector<int> sel;
  int blind_searches = 0, targets = 0, ties = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    const FlockingParams prm = random_params(rng);
    const auto obs = random_scene(rng, static_cast<int>(rng() % 10));
    const bool target = rng() % 3 == 0;
    const Vec2 goal = random_goal(rng, target);
    const FlockingOutput old = legacy::flocking_command(prm, obs, goal, target);
    flocking_command_unchecked(prm, obs, goal, target, ws, fast);
    expect_same(fast, old, trial);
    expect_same(flocking_command(prm, obs, goal, target), old, trial);
    // Without the heading (Algorithm 1's use), everything else unchanged.
    FlockingOutput nh;
    flocking_command_unchecked(prm, obs, goal, target, ws, nh, kFlockingNoHeading);
    EXPECT_EQ(nh.heading, wrap_angle(old.psi));
    nh.heading = old.heading;
    expect_same(nh, old, trial);
    select_neighbours_unchecked(prm, obs, ws, sel);
    EXPECT_EQ(sel, legacy::select_neighbours(prm, obs)) << "trial " << trial;
    EXPECT_EQ(select_neighbours(prm, obs), sel) << "trial " << trial;
    targets += old.target_in_n;
    blind_searches += std::abs(wrap_angle(old.heading - old.psi)) > 0.0;
    if (static_cast<int>(old.selected.size()) > prm.k_neighbours) ++ties;
  }
  // The scenes reached the cases the fast paths special-case.
  EXPECT_GT(blind_searches, 200);
  EXPECT_GT(targets, 200);
  EXPECT_GT(ties, 20);
}

TEST(FlockingFast, BlindSpotHeadingEqualsLegacy) {
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<double> ang(-3.0 * kPi, 3.0 * kPi), fov(90.0, 360.0);
  for (int trial = 0; trial < 3000; ++trial) {
    std::vector<double> b(rng() % 8);
    for (double& x : b) x = ang(rng);
    const double pref = ang(rng), f = fov(rng), margin = (trial % 3) * 5.0;
    EXPECT_EQ(blind_spot_heading(pref, b, f, margin),
              legacy::blind_spot_heading(pref, b, f, margin))
        << "trial " << trial;
  }
}

// Algorithm 1 on the unchecked law equals get_nbhd + the law of before (legacy) and the
// public checked desired_velocity, for every oUAV, under both focal rules.
TEST(FlockingFast, VelocityEstimatorEqualsLegacyLaw) {
  std::mt19937_64 rng(99);
  for (int rule = 0; rule < 2; ++rule) {
    VelocityEstimatorParams vp;
    vp.focal_rule = static_cast<FocalRule>(rule);
    vp.limit_acceleration = false;  // the reported v_d^i is then the law's, unchanged
    for (int trial = 0; trial < 600; ++trial) {
      vp.flocking = random_params(rng);
      VelocityEstimator est(vp);  // one estimator, stepped on new scenes: scratch reuse
      for (int k = 0; k < 2; ++k) {
        auto obs = random_scene(rng, 1 + static_cast<int>(rng() % 8));
        for (auto& o : obs) o.p_cov = Mat2::Identity() * 0.2;  // check_inputs-valid
        const bool target = rng() % 3 == 0;
        const Vec2 goal = random_goal(rng, target), v_self(1.0, -0.5);
        const auto ms = est.step(0.1 * (k + 1), obs, v_self, goal, target);
        ASSERT_EQ(ms.size(), obs.size());
        const std::vector<int> nf = legacy::select_neighbours(vp.flocking, obs);
        for (std::size_t i = 0; i < obs.size(); ++i) {
          Vec2 vd_old;
          int n_old = 0;
          bool focal_old = false;
          if (rule == 0) {
            const auto nb = legacy::neighbourhood_of(vp.flocking, obs, nf, i);
            const FlockingOutput o =
                legacy::flocking_command(vp.flocking, nb, goal - obs[i].p, target);
            vd_old = o.v_d;
            n_old = static_cast<int>(o.selected.size());
            for (int s : o.selected) focal_old |= nb[static_cast<std::size_t>(s)].id == -1;
          } else {
            bool fa = false;
            int nn = 0;
            vd_old =
                VelocityEstimator::desired_velocity(vp, obs, nf, i, v_self, goal, target, &fa, &nn);
            n_old = nn;
            focal_old = fa;
          }
          bool fa = false;
          int nn = 0;
          const Vec2 vd_pub =
              VelocityEstimator::desired_velocity(vp, obs, nf, i, v_self, goal, target, &fa, &nn);
          EXPECT_EQ(ms[i].n_neighbourhood, n_old) << "rule " << rule << " trial " << trial;
          EXPECT_EQ(ms[i].focal_added, focal_old) << "rule " << rule << " trial " << trial;
          EXPECT_EQ(nn, n_old);
          EXPECT_EQ(fa, focal_old);
          EXPECT_EQ(vd_pub, vd_old);
          EXPECT_EQ(ms[i].v_d, vd_old) << "rule " << rule << " trial " << trial << " i " << i;
        }
      }
    }
  }
}

}  // namespace
}  // namespace swarmfly
