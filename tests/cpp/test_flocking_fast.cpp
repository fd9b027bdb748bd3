// The unchecked, allocation-free entries of the flocking law (flocking_command_unchecked,
// select_neighbours_unchecked) and Algorithm 1 on them (VelocityEstimator::step) against the
// implementation before the fast paths (tests/cpp/flocking_legacy.hpp, a verbatim copy, angle
// arithmetic throughout) on randomised scenes: ties in distance, shadowed (Gabriel) and
// uncertain tracks, neighbours in the blind spot, targets inside d_min, both weight forms, with
// workspaces and outputs reused across scenes. The fast path tests angles as dot products of
// unit vectors, so it is no longer bit-identical: every continuous output agrees to 1e-12
// (absolute, relative above 1) and every discrete one (N, rules, target_in_n, the flags) is the
// same, except on scenes with an angle within kBoundary of a threshold of the law (counted,
// and required to be rare). The checked entries run the same core: bit-identical to the
// unchecked ones.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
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

// A random scene and goal for the law under prm, with its geometry (flocking_geometry into
// geo) and the positions and velocities of the list as the array entries read them. Draws
// the scene, the target flag and the goal from rng, in that order.
struct LawCase {
  std::vector<NeighbourEstimate> obs;
  bool target = false;
  Vec2 goal;
  std::vector<Vec2> p, v;
};
LawCase random_case(const FlockingParams& prm, std::mt19937_64& rng, FlockingWorkspace& geo) {
  LawCase c;
  c.obs = random_scene(rng, static_cast<int>(rng() % 10));
  c.target = rng() % 3 == 0;
  c.goal = random_goal(rng, c.target);
  flocking_geometry(prm, c.obs, geo);
  for (const auto& o : c.obs) {
    c.p.push_back(o.p);
    c.v.push_back(o.v);
  }
  return c;
}

// Without the heading both outputs give NaN there (NaN != NaN): checked, then set equal.
void expect_nan_heading_then_clear(FlockingOutput& x, FlockingOutput& y, int trial) {
  EXPECT_TRUE(std::isnan(x.heading) && std::isnan(x.psi)) << "trial " << trial;
  EXPECT_TRUE(std::isnan(y.heading) && std::isnan(y.psi)) << "trial " << trial;
  x.heading = y.heading = x.psi = y.psi = 0.0;
}
// Why scenes were excluded: at min_sep, at triangle_angle, a bearing-order tie, at the
// blind-spot bound.
int g_reasons[4] = {0, 0, 0, 0};
constexpr double kTol = 1e-12;       // continuous outputs: |a - b| <= kTol max(1, |a|, |b|)
constexpr double kBoundary = 1e-12;  // [rad] an angle this close to a threshold is a tie

bool near(double a, double b) {
  return std::abs(a - b) <= kTol * std::max({1.0, std::abs(a), std::abs(b)});
}
bool near(const Vec2& a, const Vec2& b) {
  return near(a.x(), b.x()) && near(a.y(), b.y());
}

// A scene within kBoundary of a decision of the law, judged on the legacy angles: two tracks
// whose bearing separation is at min_angular_separation or triangle_angle (or nil: their
// bearing order is a tie), or a tracked bearing (or the target's) whose clearance from the rear
// of Psi is at the blind-spot bound half + 1e-6. Conservative: every nonzero track counts,
// whether selected or not.
bool near_boundary(const FlockingParams& prm, const std::vector<NeighbourEstimate>& obs,
                   const Vec2& goal, bool target, double psi,
                   const std::vector<int>* selected = nullptr) {
  const double deg = kPi / 180.0;
  std::vector<double> phi, rho;
  std::vector<Vec2> pos;
  std::vector<char> in_n;
  for (std::size_t j = 0; j < obs.size(); ++j) {
    const Vec2& p = obs[j].p;
    const double d = p.norm();
    if (d <= 1e-9) continue;
    phi.push_back(std::atan2(p.y(), p.x()));
    rho.push_back(d);
    pos.push_back(p);
    in_n.push_back(selected == nullptr || std::find(selected->begin(), selected->end(),
                                                    static_cast<int>(j)) != selected->end());
  }
  for (std::size_t a = 0; a < phi.size(); ++a)
    for (std::size_t b = 0; b < a; ++b) {
      const double ang = std::abs(wrap_angle(phi[a] - phi[b]));
      // Two tracks at the very same place are no tie: equal keys either way, index order.
      if (std::abs(ang - prm.min_angular_separation_deg * deg) < kBoundary ||
          std::abs(ang - prm.triangle_angle_deg * deg) < kBoundary ||
          (ang < kBoundary && pos[a] != pos[b] && in_n[a] && in_n[b])) {
        ++g_reasons[std::abs(ang - prm.min_angular_separation_deg * deg) < kBoundary ? 0
                    : std::abs(ang - prm.triangle_angle_deg * deg) < kBoundary       ? 1
                                                                                     : 2];
        return true;
      }
    }
  const double bound = (0.5 * (360.0 - prm.fov_deg) + prm.blind_margin_deg) * deg + 1e-6;
  const double r_t = goal.norm();
  if (target && r_t > 1e-9 && r_t <= prm.heading_radius) {
    phi.push_back(std::atan2(goal.y(), goal.x()));
    rho.push_back(r_t);
  }
  for (std::size_t a = 0; a < phi.size(); ++a)
    if (rho[a] <= prm.heading_radius &&
        std::abs(std::abs(wrap_angle(phi[a] - psi - kPi)) - bound) < kBoundary) {
      ++g_reasons[3];
      return true;
    }
  return false;
}

// The speed limit sits at its threshold (the unlimited speed within kTol of v_max).
bool speed_at_limit(const FlockingParams& prm, const FlockingOutput& a, const FlockingOutput& b) {
  auto at = [&](const FlockingOutput& o) {
    return !o.speed_limited && near(o.v_d.norm(), prm.v_max);
  };
  return at(a) || at(b);
}

void expect_near(const FlockingOutput& a, const FlockingOutput& b, int trial) {
  // Discrete outputs: the same decisions.
  ASSERT_EQ(a.selected, b.selected) << "trial " << trial;
  EXPECT_EQ(a.rules, b.rules) << "trial " << trial;
  EXPECT_EQ(a.target_in_n, b.target_in_n) << "trial " << trial;
  EXPECT_EQ(a.speed_limited, b.speed_limited) << "trial " << trial;
  EXPECT_EQ(a.safety_active, b.safety_active) << "trial " << trial;
  // Continuous outputs to kTol.
  EXPECT_TRUE(near(a.v_d, b.v_d)) << "trial " << trial << ": " << a.v_d.transpose() << " vs "
                                  << b.v_d.transpose();
  EXPECT_TRUE(near(wrap_angle(a.heading - b.heading), 0.0)) << "trial " << trial;
  EXPECT_TRUE(near(wrap_angle(a.psi - b.psi), 0.0)) << "trial " << trial;
  EXPECT_TRUE(near(a.r_d, b.r_d)) << "trial " << trial;
  EXPECT_TRUE(near(a.r_d_dot, b.r_d_dot)) << "trial " << trial;
  ASSERT_EQ(a.weights.size(), b.weights.size()) << "trial " << trial;
  for (std::size_t k = 0; k < a.weights.size(); ++k)
    EXPECT_TRUE(near(a.weights[k], b.weights[k])) << "trial " << trial << " k " << k;
  EXPECT_TRUE(near(a.target_weight, b.target_weight)) << "trial " << trial;
  EXPECT_TRUE(near(a.v_g, b.v_g)) << "trial " << trial;
}

void expect_same(const FlockingOutput& a, const FlockingOutput& b, int trial) {
  // Bit for bit: the checked entries run the very core of the unchecked ones.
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

TEST(FlockingFast, UncheckedNearLegacyAndEqualsChecked) {
  std::mt19937_64 rng(2024);
  FlockingWorkspace ws;  // reused across scenes of every size, as the stack does
  FlockingOutput fast;
  std::vector<int> sel;
  const int trials = 4000;
  int blind_searches = 0, targets = 0, ties = 0, boundary = 0, triangles = 0;
  for (int trial = 0; trial < trials; ++trial) {
    const FlockingParams prm = random_params(rng);
    const auto obs = random_scene(rng, static_cast<int>(rng() % 10));
    const bool target = rng() % 3 == 0;
    const Vec2 goal = random_goal(rng, target);
    const FlockingOutput old = legacy::flocking_command(prm, obs, goal, target);
    flocking_command_unchecked(prm, obs, goal, target, ws, fast);
    // The checked entry and the unchecked one: the same core, bit for bit.
    expect_same(flocking_command(prm, obs, goal, target), fast, trial);
    select_neighbours_unchecked(prm, obs, ws, sel);
    EXPECT_EQ(select_neighbours(prm, obs), sel) << "trial " << trial;
    // Without the heading (Algorithm 1's use): Psi's angle and the heading are not computed
    // (NaN), everything else unchanged, bit for bit.
    FlockingOutput nh;
    flocking_command_unchecked(prm, obs, goal, target, ws, nh, kFlockingNoHeading);
    EXPECT_TRUE(std::isnan(nh.heading)) << "trial " << trial;
    EXPECT_TRUE(std::isnan(nh.psi)) << "trial " << trial;
    nh.heading = fast.heading;
    nh.psi = fast.psi;
    expect_same(nh, fast, trial);
    if (near_boundary(prm, obs, goal, target, old.psi, &old.selected) ||
        speed_at_limit(prm, old, fast)) {
      ++boundary;
      continue;
    }
    // Against the angle arithmetic of before: the same decisions, outputs to 1e-12.
    expect_near(fast, old, trial);
    EXPECT_EQ(sel, legacy::select_neighbours(prm, obs)) << "trial " << trial;
    for (int r : old.rules) triangles += r == static_cast<int>(Rule::Triangle);
    targets += old.target_in_n;
    blind_searches += std::abs(wrap_angle(old.heading - old.psi)) > 0.0;
    if (static_cast<int>(old.selected.size()) > prm.k_neighbours) ++ties;
  }
  // Scenes at a decision boundary are rare: in practice two selected tracks that the
  // generator put at the same bearing to rounding (a lattice point and the 60-degree rotation
  // of its neighbour, equal distances too), whose bearing order is then rounding noise.
  std::printf(
      "near a decision boundary: %d of %d scenes (min_sep %d, triangle_angle %d, bearing-order "
      "tie %d, blind spot %d)\n",
      boundary, trials, g_reasons[0], g_reasons[1], g_reasons[2], g_reasons[3]);
  EXPECT_LE(boundary, trials / 50);
  // The scenes reached the cases the fast paths special-case.
  EXPECT_GT(triangles, 1000);
  EXPECT_GT(blind_searches, 200);
  EXPECT_GT(targets, 200);
  EXPECT_GT(ties, 20);
}

// The array entries (FlockingObsArrays: what Algorithm 1 hands the law from its pair table)
// equal the NeighbourEstimate-list entries bit for bit on the same scenes: every output
// field, with and without the heading (the blind-spot search computes the bearings itself
// there), with and without a given selection; the arrays are padded with entries that must
// not matter (read through the size only).
TEST(FlockingFast, ArrayEntriesEqualListEntries) {
  std::mt19937_64 rng(4242);
  FlockingWorkspace ws_list, ws_arr, geo;
  FlockingOutput a, b;
  std::vector<int> sel_list, sel_arr;
  int searches = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    const FlockingParams prm = random_params(rng);
    LawCase lc = random_case(prm, rng, geo);
    const auto& obs = lc.obs;
    const bool target = lc.target;
    const Vec2 goal = lc.goal;
    std::vector<Vec2>& p = lc.p;
    std::vector<Vec2>& v = lc.v;
    std::vector<double> dist = geo.dist;
    std::vector<Vec2> u = geo.u;
    std::vector<unsigned char> trusted = geo.trusted;
    p.emplace_back(1.0, 1.0);  // padding beyond size: never read
    v.emplace_back(1.0, 1.0);
    dist.push_back(std::sqrt(2.0));
    u.emplace_back(1.0, 0.0);
    trusted.push_back(1);
    const FlockingObsArrays arr{obs.size(),  p.data(), v.data(),
                                dist.data(), u.data(), trusted.data()};
    select_neighbours_unchecked(prm, obs, ws_list, sel_list);
    select_neighbours_unchecked(prm, arr, ws_arr, sel_arr);
    EXPECT_EQ(sel_list, sel_arr) << "trial " << trial;
    for (unsigned flags : {0u, static_cast<unsigned>(kFlockingNoHeading)}) {
      const bool no_heading = flags != 0u;
      auto same = [&](FlockingOutput& x, FlockingOutput& y) {
        if (no_heading) expect_nan_heading_then_clear(x, y, trial);
        expect_same(x, y, trial);
      };
      flocking_command_unchecked(prm, obs, goal, target, ws_list, a, flags);
      flocking_command_unchecked(prm, arr, goal, target, ws_arr, b, flags);
      if (!no_heading) searches += std::abs(wrap_angle(a.heading - a.psi)) > 0.0;
      const FlockingOutput a0 = a;  // for the later comparisons (same() zeroes the NaNs)
      FlockingOutput a2 = a0;
      same(a, b);
      // The selection handed over (kFlockingSelectionGiven): the law on it alone.
      b.selected = a.selected;
      flocking_command_unchecked(prm, arr, goal, target, ws_arr, b,
                                 flags | kFlockingSelectionGiven);
      same(a2, b);
      // Command only (Algorithm 1): weights and rules left as they were, the rest the same.
      FlockingOutput c;
      c.weights = {-1.0};
      c.rules = {-1, -1};
      flocking_command_unchecked(prm, arr, goal, target, ws_arr, c, flags | kFlockingCommandOnly);
      EXPECT_EQ(c.weights, std::vector<double>{-1.0}) << "trial " << trial;
      EXPECT_EQ(c.rules, (std::vector<int>{-1, -1})) << "trial " << trial;
      FlockingOutput a3 = a0;
      c.weights = a3.weights;
      c.rules = a3.rules;
      same(a3, c);
    }
  }
  EXPECT_GT(searches, 100);  // the heading search (bearings computed there) was reached
}

// One workspace kept across calls whose params (thresholds) and flags change from call to
// call equals a fresh workspace per call, bit for bit: a call compares only the cached
// thresholds it reads (a call without the heading leaves a stale cos_clear behind, which the
// next call with the heading must refresh), and the array entry's compiled-in flag
// combinations of Algorithm 1 (no heading + command only, with and without a given
// selection) equal the general path (the list entry) on the same flags.
TEST(FlockingFast, SharedWorkspaceAndFixedFlagPathsEqualFresh) {
  std::mt19937_64 rng(777);
  FlockingWorkspace shared_sel, shared_law, geo;
  FlockingOutput a, b;
  std::vector<int> sel_shared, sel_fresh;
  const unsigned combos[] = {
      0u,
      kFlockingNoHeading,
      kFlockingNoHeading | kFlockingCommandOnly,
      kFlockingNoHeading | kFlockingCommandOnly | kFlockingSelectionGiven,
      kFlockingCommandOnly | kFlockingSelectionGiven,
      kFlockingSelectionGiven,
  };
  int given_runs = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    // A few params sets reused in random order, so that calls with stale and with current
    // caches interleave.
    std::mt19937_64 prm_rng(static_cast<unsigned>(rng() % 4));
    const FlockingParams prm = random_params(prm_rng);
    const LawCase lc = random_case(prm, rng, geo);
    const auto& obs = lc.obs;
    const bool target = lc.target;
    const Vec2 goal = lc.goal;
    const FlockingObsArrays arr{obs.size(),      lc.p.data(),  lc.v.data(),
                                geo.dist.data(), geo.u.data(), geo.trusted.data()};
    {
      FlockingWorkspace fresh;
      select_neighbours_unchecked(prm, arr, shared_sel, sel_shared);
      select_neighbours_unchecked(prm, arr, fresh, sel_fresh);
      EXPECT_EQ(sel_shared, sel_fresh) << "trial " << trial;
    }
    const unsigned flags = combos[rng() % 6];
    FlockingWorkspace fresh;
    a.weights = b.weights = {-1.0};
    a.rules = b.rules = {-1};
    if ((flags & kFlockingSelectionGiven) != 0u) {
      a.selected = b.selected = sel_fresh;
      ++given_runs;
    }
    // The shared workspace on the arrays (the fixed paths), the fresh one on the list (the
    // general path, geometry computed anew).
    flocking_command_unchecked(prm, arr, goal, target, shared_law, a, flags);
    flocking_command_unchecked(prm, obs, goal, target, fresh, b, flags);
    if ((flags & kFlockingNoHeading) != 0u) expect_nan_heading_then_clear(a, b, trial);
    expect_same(a, b, trial);
  }
  EXPECT_GT(given_runs, 1000);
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

// Every candidate geometry a step of Algorithm 1 evaluates (the focal UAV's, and each oUAV's:
// the others and f relative to it) is away from the thresholds (near_boundary, no target).
bool step_near_boundary(const FlockingParams& prm, const std::vector<NeighbourEstimate>& obs) {
  if (near_boundary(prm, obs, Vec2::Zero(), false, 0.0)) return true;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    std::vector<NeighbourEstimate> seen;
    for (std::size_t j = 0; j < obs.size(); ++j) {
      NeighbourEstimate e = obs[j];
      e.p = j == i ? Vec2(-obs[i].p) : Vec2(obs[j].p - obs[i].p);
      seen.push_back(e);
    }
    if (near_boundary(prm, seen, Vec2::Zero(), false, 0.0)) return true;
  }
  return false;
}

// Algorithm 1 on the unchecked law equals get_nbhd + the law of before (legacy) to 1e-12 with
// the same neighbourhoods, and the public checked desired_velocity bit for bit, for every
// oUAV, under both focal rules.
TEST(FlockingFast, VelocityEstimatorNearLegacyLaw) {
  std::mt19937_64 rng(99);
  int steps = 0, boundary = 0;
  for (int rule = 0; rule < 2; ++rule) {
    VelocityEstimatorParams vp;
    vp.focal_rule = static_cast<FocalRule>(rule);
    vp.limit_acceleration = false;  // the reported v_d^i is then the law's, unchanged
    for (int trial = 0; trial < 600; ++trial) {
      vp.flocking = random_params(rng);
      VelocityEstimator est(vp);  // one estimator, stepped on new scenes: scratch reuse
      for (int k = 0; k < 2; ++k) {
        auto obs = random_scene(rng, 1 + static_cast<int>(rng() % 8));
        // check_inputs-valid; some untrusted (sigma > max_position_sigma): f too, seen from them
        for (auto& o : obs) o.p_cov = Mat2::Identity() * (rng() % 5 == 0 ? 20.0 : 0.2);
        const bool target = rng() % 3 == 0;
        const Vec2 goal = random_goal(rng, target), v_self(1.0, -0.5);
        const auto ms = est.step(0.1 * (k + 1), obs, v_self, goal, target);
        ASSERT_EQ(ms.size(), obs.size());
        ++steps;
        if (step_near_boundary(vp.flocking, obs)) {
          ++boundary;
          continue;
        }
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
          EXPECT_EQ(vd_pub, ms[i].v_d) << "rule " << rule << " trial " << trial << " i " << i;
          EXPECT_TRUE(near(ms[i].v_d, vd_old))
              << "rule " << rule << " trial " << trial << " i " << i;
        }
      }
    }
  }
  // Conservative: an order tie between ANY two tracks of a view excludes the step.
  std::printf("Algorithm 1 steps near a decision boundary: %d of %d\n", boundary, steps);
  EXPECT_LE(boundary, steps / 20);
}

}  // namespace
}  // namespace swarmfly
