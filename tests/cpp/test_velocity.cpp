// Tests of the first-order fit of eq:ve (and, below, of Algorithm 1).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>

#include "swarmfly/first_order_fit.hpp"
#include "swarmfly/flocking.hpp"
#include "swarmfly/velocity.hpp"

namespace swarmfly {
namespace {

// Simulate eq:ve with equation noise w ~ N(0, sigma^2) on both axes, input a random
// piecewise-constant profile.
void simulate(double q1, double q2, double sigma, int n, unsigned seed, VelocitySeries& ve,
              VelocitySeries& vd) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::uniform_real_distribution<double> level(-5.0, 5.0);
  ve.resize(n, 2);
  vd.resize(n, 2);
  Eigen::RowVector2d u(level(rng), level(rng));
  ve.row(0).setZero();
  vd.row(0) = u;
  for (int k = 1; k < n; ++k) {
    if (k % 15 == 0) u = Eigen::RowVector2d(level(rng), level(rng));
    vd.row(k) = u;
    for (int a = 0; a < 2; ++a) ve(k, a) = q1 * ve(k - 1, a) + q2 * u(a) + sigma * noise(rng);
  }
}

TEST(FirstOrderFit, RecoversKnownParametersWithinNoiseDerivedTolerance) {
  const double q1 = 0.82, q2 = 0.18, sigma = 0.05;
  std::vector<VelocitySeries> ve(3), vd(3);
  for (int j = 0; j < 3; ++j)
    simulate(q1, q2, sigma, 200, 11u + static_cast<unsigned>(j), ve[j], vd[j]);
  const FirstOrderFit f = fit_first_order(ve, vd);
  EXPECT_EQ(f.n_equations, 3 * 2 * 199);
  // The standard error sigma sqrt(diag (X^T X)^-1) is computed by the fit from its
  // residuals; the truth lies within 5 of them (probability of failing < 1e-6 per q).
  EXPECT_NEAR(f.q1, q1, 5.0 * f.q1_std);
  EXPECT_NEAR(f.q2, q2, 5.0 * f.q2_std);
  // The residual spread is the equation noise (chi-square with ~1190 dof: +-10 % is > 4 sd).
  EXPECT_NEAR(f.residual_sigma, sigma, 0.1 * sigma);
  EXPECT_NEAR(f.q1, f.q1_closed_form, 1e-6);
  EXPECT_NEAR(f.q2, f.q2_closed_form, 1e-6);
  EXPECT_NEAR(f.residual_mean, 0.0, 5.0 * sigma / std::sqrt(f.n_equations));
}

TEST(FirstOrderFit, NoiselessDataIsExact) {
  VelocitySeries ve, vd;
  simulate(0.7, 0.25, 0.0, 60, 3u, ve, vd);
  const FirstOrderFit f = fit_first_order({ve}, {vd});
  EXPECT_NEAR(f.q1, 0.7, 1e-9);
  EXPECT_NEAR(f.q2, 0.25, 1e-9);
  EXPECT_LT(f.residual_max_abs, 1e-9);
  EXPECT_NEAR(f.dc_gain, 0.25 / 0.3, 1e-8);
}

TEST(FirstOrderFit, BadInputThrows) {
  VelocitySeries ve, vd;
  simulate(0.8, 0.2, 0.01, 40, 5u, ve, vd);
  // too short
  EXPECT_THROW(fit_first_order({ve.topRows(1)}, {vd.topRows(1)}), std::invalid_argument);
  EXPECT_THROW(fit_first_order({ve.topRows(2)}, {vd.topRows(2)}), std::invalid_argument);
  // mismatched
  EXPECT_THROW(fit_first_order({ve}, {vd.topRows(30)}), std::invalid_argument);
  EXPECT_THROW(fit_first_order({ve, ve}, {vd}), std::invalid_argument);
  EXPECT_THROW(fit_first_order({}, {}), std::invalid_argument);
  // NaN, inf
  VelocitySeries bad = ve;
  bad(7, 1) = std::nan("");
  EXPECT_THROW(fit_first_order({bad}, {vd}), std::invalid_argument);
  bad = vd;
  bad(3, 0) = INFINITY;
  EXPECT_THROW(fit_first_order({ve}, {bad}), std::invalid_argument);
  // constant input
  VelocitySeries c = vd;
  c.setConstant(2.0);
  try {
    fit_first_order({ve}, {c});
    FAIL() << "constant input accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("constant input"), std::string::npos) << e.what();
  }
  // v_e proportional to v_d (steady state everywhere): rank deficient
  VelocitySeries prop = 0.9 * vd;
  prop.topRows(prop.rows() - 1) = 0.9 * vd.bottomRows(vd.rows() - 1);  // v_e(k) = 0.9 v_d(k+1)
  EXPECT_THROW(fit_first_order({prop}, {vd}), std::invalid_argument);
  // options
  FirstOrderFitOptions o;
  o.min_equations = 2;
  EXPECT_THROW(fit_first_order({ve}, {vd}, o), std::invalid_argument);
}

// ------------------------------------------------------------------ Algorithm 1

// A perturbed triangular lattice of n UAVs with spacing ~d (world frame), random velocities.
void formation(int n, double d, double jitter, unsigned seed, std::vector<Vec2>& x,
               std::vector<Vec2>& v) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  x.clear();
  v.clear();
  const int cols = 3;
  for (int k = 0; k < n; ++k) {
    const int r = k / cols, c = k % cols;
    x.emplace_back(d * (c + 0.5 * (r % 2)) + jitter * g(rng), d * 0.866 * r + jitter * g(rng));
    v.emplace_back(4.0 + g(rng), g(rng));
  }
}

// UAV a's surroundings: every other UAV, relative to a, exact (p_cov = 0).
std::vector<NeighbourEstimate> seen_by(int a, const std::vector<Vec2>& x,
                                       const std::vector<Vec2>& v) {
  std::vector<NeighbourEstimate> obs;
  for (int j = 0; j < static_cast<int>(x.size()); ++j) {
    if (j == a) continue;
    NeighbourEstimate e;
    e.id = j;
    e.p = x[j] - x[a];
    e.v = v[j] - v[a];
    obs.push_back(e);
  }
  return obs;
}

TEST(VelocityEstimator, CandidateRuleReproducesCommandExactlyWhenFullyObservable) {
  VelocityEstimatorParams prm;
  prm.focal_rule = FocalRule::Candidate;
  prm.self_id = 100;
  const Vec2 goal(400.0, 150.0);
  int compared = 0;
  for (unsigned seed = 1; seed <= 20; ++seed) {
    std::vector<Vec2> x, v;
    formation(7, 11.0, 2.5, seed, x, v);
    const int f = 3;
    const std::vector<NeighbourEstimate> of = seen_by(f, x, v);
    const std::vector<int> nf = select_neighbours(prm.flocking, of);
    for (std::size_t i = 0; i < of.size(); ++i) {
      const int ui = static_cast<int>(of[i].id);
      const Vec2 truth = flocking_command(prm.flocking, seen_by(ui, x, v), goal - x[ui], false).v_d;
      const Vec2 est =
          VelocityEstimator::desired_velocity(prm, of, nf, i, v[f], goal - x[f], false);
      EXPECT_LT((est - truth).norm(), 1e-9) << "seed " << seed << " oUAV " << ui;
      ++compared;
    }
  }
  EXPECT_EQ(compared, 20 * 6);
}

TEST(VelocityEstimator, PaperRuleIsExactWhenItsNeighbourhoodIsTheTrueOne) {
  // The paper's rule selects N^i without f and adds f iff i is in N^f, so it is exact when
  // the resulting N^i is i's true one: f mutual, and f not blocking any of i's others.
  VelocityEstimatorParams prm;  // FocalRule::Paper
  prm.self_id = 100;
  const Vec2 goal(-300.0, 250.0);
  int same = 0, total = 0;
  for (unsigned seed = 1; seed <= 20; ++seed) {
    std::vector<Vec2> x, v;
    formation(7, 11.0, 2.5, seed, x, v);
    const int f = 4;
    const std::vector<NeighbourEstimate> of = seen_by(f, x, v);
    const std::vector<int> nf = select_neighbours(prm.flocking, of);
    for (std::size_t i = 0; i < of.size(); ++i) {
      const int ui = static_cast<int>(of[i].id);
      const std::vector<NeighbourEstimate> oi = seen_by(ui, x, v);
      const FlockingOutput truth = flocking_command(prm.flocking, oi, goal - x[ui], false);
      std::vector<std::int64_t> true_ids, est_ids;
      for (int s : truth.selected) true_ids.push_back(oi[static_cast<std::size_t>(s)].id);
      const std::vector<NeighbourEstimate> nb =
          VelocityEstimator::neighbourhood_of(prm, of, nf, i, v[f]);
      for (int s : select_neighbours(prm.flocking, nb)) {
        const std::int64_t id = nb[static_cast<std::size_t>(s)].id;
        est_ids.push_back(id == prm.self_id ? f : id);
      }
      std::sort(true_ids.begin(), true_ids.end());
      std::sort(est_ids.begin(), est_ids.end());
      ++total;
      if (true_ids != est_ids) continue;
      ++same;
      const Vec2 est =
          VelocityEstimator::desired_velocity(prm, of, nf, i, v[f], goal - x[f], false);
      EXPECT_LT((est - truth.v_d).norm(), 1e-9) << "seed " << seed << " oUAV " << ui;
    }
  }
  // Gabriel selection is symmetric, so the rule fails only through f blocking one of i's
  // others or the k / angular-separation rules.
  EXPECT_GT(same, total / 2);
  std::printf("paper rule: N^i exact in %d of %d fully observable cases\n", same, total);
}

// Closed loop, exact states, every UAV sees every other, the plant is eq:ve itself (a
// zero-order-hold first-order response) after the controller's acceleration limit: the
// estimator must reproduce every neighbour's velocity at every step.
TEST(VelocityEstimator, ClosedLoopWithExactStatesTracksTrueVelocitiesExactly) {
  VelocityEstimatorParams prm;
  prm.focal_rule = FocalRule::Candidate;
  prm.self_id = 100;
  prm.spread_covariance = false;
  const double dt = prm.dt_model;
  std::vector<Vec2> x, v;
  formation(6, 12.0, 2.0, 9u, x, v);
  const Vec2 goal(600.0, 100.0);
  const int f = 2;
  VelocityEstimator est(prm);
  std::vector<Vec2> cmd(x.size());
  double worst = 0.0;
  int limited = 0;
  for (int k = 0; k <= 80; ++k) {
    // Sense (exact bank of f), estimate.
    const std::vector<NeighbourEstimate> of = seen_by(f, x, v);
    const std::vector<VelocityMeasurement> out = est.step(k * dt, of, v[f], goal - x[f], false);
    ASSERT_EQ(out.size(), of.size());
    for (std::size_t i = 0; i < of.size(); ++i) {
      const Vec2 truth = v[static_cast<std::size_t>(of[i].id)];
      worst = std::max(worst, (out[i].v - truth).norm());
      EXPECT_EQ(out[i].restarted, k == 0);
    }
    // Every UAV commands and moves. Its first command is limited from its velocity, as
    // every stack limits its own first command and a restarted estimate is limited from the
    // bank's velocity (unlimited, the estimates of the first periods were 3 m/s off here).
    for (std::size_t a = 0; a < x.size(); ++a) {
      const Vec2 raw =
          flocking_command(prm.flocking, seen_by(static_cast<int>(a), x, v), goal - x[a], false)
              .v_d;
      const Vec2 c = limit_acceleration(prm.flocking, k == 0 ? v[a] : cmd[a], raw, dt);
      limited += (c - raw).norm() > 1e-6;
      cmd[a] = c;
    }
    for (std::size_t a = 0; a < x.size(); ++a) {
      x[a] += dt * v[a];
      v[a] = prm.q1 * v[a] + prm.q2 * cmd[a];
    }
  }
  EXPECT_LT(worst, 1e-9);
  EXPECT_GT(limited, 0);  // the acceleration limit was exercised
}

// A restart is limited from the bank's velocity held to v_max (as each stack holds its own
// first command), over the time since the estimator's first step; reset() starts that clock
// again.
TEST(VelocityEstimator, RestartLimitHoldsTheStartToVmaxAndRestartsWithReset) {
  VelocityEstimatorParams prm;
  const double r1 = prm.flocking.a_max * prm.dt_model;  // the radius at the first step
  auto one = [](std::int64_t id, const Vec2& v_rel) {
    NeighbourEstimate e;
    e.id = id;
    e.p = Vec2(13.0, 0.0);
    e.v = v_rel;
    e.p_cov = Mat2::Identity() * 0.1;
    return std::vector<NeighbourEstimate>{e};
  };
  const Vec2 goal(200.0, 0.0);
  {  // a bank velocity of 20 m/s starts from v_max, 8 m/s
    VelocityEstimator est(prm);
    const auto out = est.step(0.0, one(1, Vec2(20.0, 0.0)), Vec2::Zero(), goal, false);
    ASSERT_TRUE(out[0].restarted);
    EXPECT_LE((out[0].v_d - Vec2(prm.flocking.v_max, 0.0)).norm(), r1 * (1 + 1e-12));
  }
  VelocityEstimator est(prm);
  est.step(0.0, one(1, Vec2::Zero()), Vec2::Zero(), goal, false);
  est.step(10.0, one(1, Vec2::Zero()), Vec2::Zero(), goal, false);
  est.reset();
  const std::vector<NeighbourEstimate> obs = one(2, Vec2::Zero());
  const Vec2 law = VelocityEstimator::desired_velocity(
      prm, obs, select_neighbours(prm.flocking, obs), 0, Vec2::Zero(), goal, false);
  ASSERT_GT(law.norm(), 3.0 * r1);  // the limit has something to act on
  const auto out = est.step(10.0, obs, Vec2::Zero(), goal, false);
  ASSERT_TRUE(out[0].restarted);
  // 10 s after the first step the radius would be 30 m/s: the law unlimited. After reset()
  // this is a first step again.
  EXPECT_LE(out[0].v_d.norm(), r1 * (1 + 1e-12));
}

TEST(VelocityEstimator, BadInputThrows) {
  VelocityEstimatorParams prm;
  prm.q1 = 1.0;
  EXPECT_THROW(prm.validate(), std::invalid_argument);
  prm = VelocityEstimatorParams();
  prm.q2 = 0.0;
  EXPECT_THROW(VelocityEstimator{prm}, std::invalid_argument);
  prm = VelocityEstimatorParams();
  VelocityEstimator est(prm);
  std::vector<NeighbourEstimate> obs(2);
  obs[0].id = 1;
  obs[0].p = Vec2(10.0, 0.0);
  obs[1].id = 1;
  obs[1].p = Vec2(0.0, 10.0);
  EXPECT_THROW(est.step(0.0, obs, Vec2::Zero(), Vec2(100.0, 0.0), false), std::invalid_argument);
  obs[1].id = prm.self_id;
  EXPECT_THROW(est.step(0.0, obs, Vec2::Zero(), Vec2(100.0, 0.0), false), std::invalid_argument);
  obs[1].id = 2;
  obs[1].p(0) = std::nan("");
  EXPECT_THROW(est.step(0.0, obs, Vec2::Zero(), Vec2(100.0, 0.0), false), std::invalid_argument);
  obs[1].p(0) = 0.0;
  obs[1].p_cov << 1.0, 0.5, 0.4, 1.0;  // not symmetric
  EXPECT_THROW(est.step(0.0, obs, Vec2::Zero(), Vec2(100.0, 0.0), false), std::invalid_argument);
  obs[1].p_cov.setZero();
  EXPECT_NO_THROW(est.step(1.0, obs, Vec2::Zero(), Vec2(100.0, 0.0), false));
  EXPECT_THROW(est.step(0.5, obs, Vec2::Zero(), Vec2(100.0, 0.0), false), std::invalid_argument);
  // A v_cov of 1e160 is finite and its determinant overflows to inf (> 0): the fast
  // pre-check bounds the entries, so check_covariance2 refuses it.
  std::vector<Mat2> v_cov(2, Mat2::Identity());
  v_cov[1] *= 1e160;
  EXPECT_THROW(est.step(2.0, obs, Vec2::Zero(), Vec2(100.0, 0.0), false, &v_cov),
               std::invalid_argument);
  v_cov[1] = Mat2::Identity() * 1e149;  // inside the bound
  EXPECT_NO_THROW(est.step(2.0, obs, Vec2::Zero(), Vec2(100.0, 0.0), false, &v_cov));
  EXPECT_EQ(est.size(), 2u);  // the failed calls changed nothing
}

// Over a stateful run (varying dt, oUAVs missing some steps), every measurement's v_d^i, |N^i|
// and focal flag are those of the public, checked desired_velocity (get_nbhd and the law
// run from scratch, without pair_geometry's table or the derived re-selection) bit for bit.
// (step is check_inputs + step_unchecked, so comparing those two could not fail.) The eq:ve
// bookkeeping (a forward walk over the states for ids in increasing
// order, a binary search otherwise, absent oUAVs kept up to max_gap) must not depend on the
// order of obs: a shuffled copy gives the same restarts, neighbourhood sizes and states per id
// (values to rounding: the law's sums run in another order), and a restart happens exactly
// when the id was never seen or last seen more than max_gap ago.
TEST(VelocityEstimator, StepsMatchTheReferenceLawAndBookkeepingIgnoresObsOrder) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  VelocityEstimatorParams prm;
  VelocityEstimator checked(prm), shuffled(prm);
  const std::vector<std::int64_t> ids = {3, 8, 11, 12, 40, 41, 97};
  std::vector<Vec2> p(ids.size()), v(ids.size());
  for (std::size_t j = 0; j < ids.size(); ++j) {
    const double a = 2.0 * 3.14159265358979 * static_cast<double>(j) / 7.0;
    p[j] = Vec2(13.0 * std::cos(a), 13.0 * std::sin(a)) + Vec2(u(rng), u(rng));
    v[j] = Vec2(u(rng), u(rng));
  }
  std::vector<double> last_seen(ids.size(), -1e9);
  std::vector<Vec2> prev_vd(ids.size(), Vec2::Zero());
  const double dts[] = {0.1, 0.1, 0.07, 0.13, 0.35, 0.6};
  double t = 0.0, t_start = 0.0;
  int restarts = 0, continued = 0, limited_restarts = 0;
  for (int k = 0; k < 300; ++k) {
    t += dts[rng() % 6];
    if (k == 0) t_start = t;
    std::vector<NeighbourEstimate> obs;
    std::vector<Mat2> vc;
    for (std::size_t j = 0; j < ids.size(); ++j) {
      p[j] += 0.1 * v[j] + 0.05 * Vec2(u(rng), u(rng));
      if (rng() % 5 == 0) continue;  // this oUAV is not tracked this step
      NeighbourEstimate e;
      e.id = ids[j];
      e.p = p[j];
      e.v = v[j] + 0.1 * Vec2(u(rng), u(rng));
      const double c = 0.1 * u(rng);
      e.p_cov << 0.5, c, c, 0.4;
      obs.push_back(e);
      vc.push_back(Mat2::Identity() * (0.3 + 0.1 * u(rng)));
    }
    const Vec2 v_self(1.0 + 0.2 * u(rng), 0.2 * u(rng)), goal(150.0 + u(rng), 30.0);
    const bool pass_cov = k % 2 == 0;
    const std::vector<VelocityMeasurement> a =
        checked.step(t, obs, v_self, goal, false, pass_cov ? &vc : nullptr);
    std::vector<std::size_t> perm(obs.size());
    for (std::size_t j = 0; j < perm.size(); ++j) perm[j] = j;
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<NeighbourEstimate> obs_s;
    std::vector<Mat2> vc_s;
    for (std::size_t j : perm) {
      obs_s.push_back(obs[j]);
      vc_s.push_back(vc[j]);
    }
    const std::vector<VelocityMeasurement> c =
        shuffled.step_unchecked(t, obs_s, v_self, goal, false, pass_cov ? &vc_s : nullptr);
    ASSERT_EQ(a.size(), obs.size());
    ASSERT_EQ(c.size(), obs.size());
    const std::vector<int> nf = select_neighbours(prm.flocking, obs);
    for (std::size_t j = 0; j < obs.size(); ++j) {
      EXPECT_EQ(a[j].id, obs[j].id);
      bool fa = false;
      int nn = -1;
      const Vec2 ref =
          VelocityEstimator::desired_velocity(prm, obs, nf, j, v_self, goal, false, &fa, &nn);
      // Continued: the command limited from the previous one, as each UAV limits its own;
      // restarted: from the bank's velocity (relative + v_self, held to v_max) over the time
      // since the estimator's first step plus one period of the model.
      const std::size_t sj =
          static_cast<std::size_t>(std::find(ids.begin(), ids.end(), a[j].id) - ids.begin());
      Vec2 v0 = obs[j].v + v_self;
      clip_speed(v0, prm.flocking.v_max);
      const Vec2 expect =
          a[j].restarted ? limit_acceleration(prm.flocking, v0, ref, (t - t_start) + prm.dt_model)
                         : limit_acceleration(prm.flocking, prev_vd[sj], ref, t - last_seen[sj]);
      if (a[j].restarted) limited_restarts += (expect - ref).norm() > 1e-9;
      EXPECT_EQ(a[j].v_d, expect) << "step " << k;
      prev_vd[sj] = a[j].v_d;
      EXPECT_EQ(a[j].n_neighbourhood, nn) << "step " << k;
      EXPECT_EQ(a[j].focal_added, fa) << "step " << k;
      // The same oUAV in the shuffled call.
      const std::size_t js =
          static_cast<std::size_t>(std::find(perm.begin(), perm.end(), j) - perm.begin());
      const VelocityMeasurement& cs = c[js];
      EXPECT_EQ(cs.id, a[j].id);
      EXPECT_EQ(cs.restarted, a[j].restarted) << "step " << k << " id " << a[j].id;
      EXPECT_EQ(cs.n_neighbourhood, a[j].n_neighbourhood);
      EXPECT_EQ(cs.focal_added, a[j].focal_added);
      EXPECT_LT((cs.v - a[j].v).norm(), 1e-9) << "step " << k << " id " << a[j].id;
      EXPECT_LT((cs.R - a[j].R).norm(), 1e-9) << "step " << k << " id " << a[j].id;
      // Restart exactly when the id is new or was absent for more than max_gap.
      const std::size_t slot =
          static_cast<std::size_t>(std::find(ids.begin(), ids.end(), a[j].id) - ids.begin());
      EXPECT_EQ(a[j].restarted, t - last_seen[slot] > prm.max_gap) << "step " << k;
      restarts += a[j].restarted;
      continued += !a[j].restarted;
      last_seen[slot] = t;
    }
    EXPECT_EQ(checked.ids(), shuffled.ids());
    // The states kept are those seen within max_gap, in increasing id.
    std::vector<std::int64_t> alive;
    for (std::size_t j = 0; j < ids.size(); ++j)
      if (t - last_seen[j] <= prm.max_gap) alive.push_back(ids[j]);
    EXPECT_EQ(checked.ids(), alive) << "step " << k;
  }
  EXPECT_GT(restarts, 50);  // both branches of the bookkeeping were exercised
  EXPECT_GT(continued, 500);
  EXPECT_GT(limited_restarts, 0);  // the restart's limit acted (the first steps)
}

}  // namespace
}  // namespace swarmfly
