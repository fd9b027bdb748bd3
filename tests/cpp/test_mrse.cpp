// Enhanced MRSE, velocity-only MRSE and adaptive fusion: properties that break if the code
// is wrong (model matrices, exact recoveries, rate limits, input checks, copy semantics).
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>
#include <string>

#include "swarmfly/fusion.hpp"
#include "swarmfly/mrse.hpp"

namespace swarmfly {
namespace {

TEST(FocalModel, MatricesAreThoseOfTheFocalModel) {
  const double dt = 0.1, tau = 0.4, ed = std::exp(-dt / tau);
  const Mat6 A = focal_transition(dt, tau);
  const auto B = focal_input(dt, tau);
  EXPECT_DOUBLE_EQ(A(2, 2), ed);
  EXPECT_DOUBLE_EQ(A(3, 3), ed);
  EXPECT_DOUBLE_EQ(A(0, 2), dt);
  EXPECT_DOUBLE_EQ(A(0, 4), dt * dt / 2);
  EXPECT_DOUBLE_EQ(A(2, 4), dt);
  EXPECT_DOUBLE_EQ(A(4, 4), 1.0);
  EXPECT_DOUBLE_EQ(B(2, 0), 1.0 - ed);
  EXPECT_DOUBLE_EQ(B(3, 1), 1.0 - ed);
  EXPECT_DOUBLE_EQ(B.row(0).norm() + B.row(4).norm() + B(2, 1) + B(3, 0), 0.0);
  // The consistent discretisation (velocity_from_acceleration = false): the same A without
  // the velocity rows' dt on the acceleration, nothing else changed.
  const Mat6 A0 = focal_transition(dt, tau, false);
  EXPECT_EQ(A0(2, 4), 0.0);
  EXPECT_EQ(A0(3, 5), 0.0);
  Mat6 diff = A - A0;
  diff(2, 4) -= dt;
  diff(3, 5) -= dt;
  EXPECT_EQ(diff.cwiseAbs().maxCoeff(), 0.0);
  // And the filter flies it: one prediction from an acceleration-only state moves the
  // velocity by dt a with the paper's A and not at all with the other.
  for (const bool vfa : {true, false}) {
    EnhancedMrseParams p;
    p.tau = tau;
    p.velocity_from_acceleration = vfa;
    EnhancedMrse f(p);
    f.reset(0.0, (Vec6() << 0, 0, 0, 0, 2.0, -1.0).finished(), Mat6::Identity());
    f.predict(dt, Vec2::Zero());
    const Vec6 x = f.state();
    EXPECT_NEAR(x(2), vfa ? 2.0 * dt : 0.0, 1e-15) << vfa;
    EXPECT_NEAR(x(3), vfa ? -1.0 * dt : 0.0, 1e-15) << vfa;
    EXPECT_NEAR(x(0), 0.5 * dt * dt * 2.0, 1e-15) << vfa;  // position: dt^2/2 a either way
    const Mat6 Ak = focal_transition(dt, tau, vfa);
    const Mat6 P = Ak * Ak.transpose() + Mat6(p.process_noise.asDiagonal()) * dt;
    EXPECT_LT((f.covariance() - P).cwiseAbs().maxCoeff(), 1e-14) << vfa;
  }
}

TEST(FocalModel, CovarianceStaysExactlySymmetric) {
  // A correlated, non-symmetric-looking start (reset symmetrizes it), then predictions with
  // IMU and position updates: P must be symmetric to the last bit, as the Kalman algebra of
  // the stack and the tuner assumes (a symmetrization that reads the matrix it overwrites
  // leaves the upper triangle averaged against the new lower one).
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n01;
  Mat6 L;
  for (int i = 0; i < 36; ++i) L.data()[i] = n01(rng);
  Mat6 P0 = L * L.transpose() + Mat6::Identity();
  P0(0, 3) += 1e-10;  // slightly asymmetric input (within reset's relative 1e-9 tolerance)
  EnhancedMrse f;
  f.reset(0.0, Vec6::Zero(), P0);
  const Mat2 R = Mat2::Identity() * 0.04;
  for (int k = 1; k <= 50; ++k) {
    const double t = 0.1 * k;
    f.predict(t - 0.05, Vec2(n01(rng), n01(rng)));
    f.update_acceleration(t - 0.05, Vec2(n01(rng), n01(rng)), R);
    f.predict(t, Vec2(n01(rng), n01(rng)));
    const Mat6& P = f.covariance();
    ASSERT_EQ((P - P.transpose()).cwiseAbs().maxCoeff(), 0.0) << "period " << k;
  }
}

TEST(FocalModel, VelocityFollowsTheFirstOrderResponseForAnyStepSplit) {
  // With zero acceleration the velocity is v_d (1 - exp(-t / tau)) however dt is split.
  EnhancedMrseParams p;
  p.tau = 0.5;
  EnhancedMrse coarse(p), fine(p);
  const Vec2 vd(5.0, -2.0);
  coarse.predict(1.0, vd);
  double t = 0.0;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> step(0.001, 0.05);
  fine.set_input(vd);
  while (t < 1.0) {
    t = std::min(1.0, t + step(rng));
    fine.predict(t);
  }
  const Vec2 expect = vd * (1.0 - std::exp(-1.0 / p.tau));
  EXPECT_NEAR((coarse.state().segment<2>(2) - expect).norm(), 0.0, 1e-12);
  EXPECT_NEAR((fine.state().segment<2>(2) - expect).norm(), 0.0, 1e-12);
}

// The focal prediction as it was first written, with a dense temporary M = A P (the
// reference of its faster form in mrse.cpp).
void focal_predict_two_pass(Vec6& x, Mat6& P, const Vec2& u, const Vec6& q, double dt, double tau,
                            bool vfa) {
  const double ed = std::exp(-dt / tau);
  const double h = dt, h2 = 0.5 * dt * dt;
  const double b = 1.0 - ed;
  const Vec2 v =
      vfa ? Vec2(ed * x.segment<2>(2) + h * x.segment<2>(4)) : Vec2(ed * x.segment<2>(2));
  x.head<2>() = x.head<2>() + h * x.segment<2>(2) + h2 * x.segment<2>(4);
  x.segment<2>(2) = v + b * u;
  Mat6 M;
  M.middleRows<2>(0) = P.middleRows<2>(0) + h * P.middleRows<2>(2) + h2 * P.middleRows<2>(4);
  if (vfa)
    M.middleRows<2>(2) = ed * P.middleRows<2>(2) + h * P.middleRows<2>(4);
  else
    M.middleRows<2>(2) = ed * P.middleRows<2>(2);
  M.middleRows<2>(4) = P.middleRows<2>(4);
  P.col(0) = M.col(0) + h * M.col(2) + h2 * M.col(4);
  P.col(1) = M.col(1) + (h * M.col(3) + h2 * M.col(5));
  if (vfa)
    P.middleCols<2>(2) = ed * M.middleCols<2>(2) + h * M.rightCols<2>();
  else
    P.middleCols<2>(2) = ed * M.middleCols<2>(2);
  P.rightCols<2>() = M.rightCols<2>();
  P.diagonal() += q * dt;
  detail::mirror_lower(P);
}

TEST(FocalModel, PredictionIsBitForBitTheTwoPassForm) {
  // EnhancedMrse predicts column by column; over a sequence of repeated and changing dt and
  // both A variants, state and covariance must be the very doubles of the two-pass form.
  std::mt19937_64 rng(17);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (const bool vfa : {true, false}) {
    EnhancedMrseParams p;
    p.tau = 0.37;
    p.velocity_from_acceleration = vfa;
    Mat6 L;
    for (int i = 0; i < 36; ++i) L.data()[i] = n01(rng);
    Mat6 P = L * L.transpose() + Mat6::Identity();
    Vec6 x;
    for (int i = 0; i < 6; ++i) x(i) = n01(rng);
    EnhancedMrse f(p, 0.0, x);
    f.reset(0.0, x, P);
    P = f.covariance();
    double t = 0.0;
    // Binary fractions: t stays exact, so the steps t - stamp() repeat to the bit.
    const double dts[] = {0.125, 0.125, 0.03125, 0.0625, 0.125, 0.125, 0.125};
    for (int k = 0; k < 200; ++k) {
      const double dt = k % 9 == 8 ? std::floor(1.0 + 200.0 * u01(rng)) / 1024.0 : dts[k % 7];
      const Vec2 u(n01(rng), n01(rng));
      t += dt;
      const double step = t - f.stamp();
      f.predict(t, u);
      focal_predict_two_pass(x, P, u, p.process_noise, step, p.tau, vfa);
      ASSERT_TRUE(f.state() == x) << "vfa " << vfa << " k " << k;
      ASSERT_TRUE(f.covariance() == P) << "vfa " << vfa << " k " << k;
      if (k % 5 == 0) {  // a correction in between, applied to both
        const Mat2 R = Mat2::Identity() * 0.04;
        const Vec2 a(n01(rng), n01(rng));
        f.update_acceleration(t, a, R);
        correct(x, P, Observed::Acceleration, innovation(x, P, Observed::Acceleration, a, R));
        ASSERT_TRUE(f.state() == x && f.covariance() == P) << "k " << k;
      }
    }
  }
}

TEST(Fusion, TrackAgeAverageWeightIsExpm1OfEachStepsDt) {
  // step() keeps -expm1(-dt / T) for the last dt; with dt changing and repeating, t_A must be
  // the recursion t_A += w (mean_age - t_A) with w evaluated at every step.
  AdaptiveFusionParams p;
  p.age_average_time = 3.0;
  AdaptiveFusion f(p);
  VioFrame vio;
  vio.count = 100;
  double t_A = p.initial_age_average;
  const double dts[] = {0.0, 0.1, 0.1, 0.25, 0.1, 0.1, 0.05, 0.05, 0.1};
  int k = 0;
  for (const double dt : dts) {
    vio.age_sum = 50.0 + 30.0 * k++;
    const FusedState s = f.step(dt, vio, Vec6::Zero());
    const double w = -std::expm1(-(k > 1 ? dt : 0.0) / p.age_average_time);  // 1st: no dt
    t_A += w * (vio.age_sum / vio.count - t_A);
    ASSERT_EQ(s.t_A, t_A) << "step " << k;
  }
}

TEST(SelfPosition, RecoversTheFocalPositionAndCombinesByInformation) {
  const Vec2 self(3.0, -4.0);
  std::vector<NeighbourObservation> obs(2);
  obs[0].p = Vec2(16.0, -4.0);
  obs[0].z = obs[0].p - self;
  obs[0].R = Vec2(1.0, 0.01).asDiagonal();
  obs[1].p = Vec2(3.0, 9.0);
  obs[1].z = obs[1].p - self;
  obs[1].R = Vec2(0.01, 1.0).asDiagonal();
  obs[1].p_cov = Vec2(0.01, 0.0).asDiagonal();
  const auto m = self_position_from_neighbours(obs);
  ASSERT_TRUE(m.has_value());
  EXPECT_EQ(m->used, 2);
  EXPECT_NEAR((m->z - self).norm(), 0.0, 1e-12);
  // x: 1/(1/1 + 1/0.02) ; y: 1/(1/0.01 + 1/1)
  EXPECT_NEAR(m->R(0, 0), 1.0 / (1.0 + 50.0), 1e-12);
  EXPECT_NEAR(m->R(1, 1), 1.0 / (100.0 + 1.0), 1e-12);
  EXPECT_NEAR(m->R(0, 1), 0.0, 1e-15);
  EXPECT_FALSE(self_position_from_neighbours({}).has_value());
}

TEST(EnhancedMrse, ConvergesToAStaticPositionFromNoisyNeighbours) {
  EnhancedMrseParams p;
  EnhancedMrse f(p);
  std::mt19937 rng(11);
  std::normal_distribution<double> n01(0.0, 1.0);
  const Vec2 self(0.0, 0.0);
  const Vec2 nb[3] = {Vec2(13, 0), Vec2(-6, 11), Vec2(-6, -11)};
  for (int k = 1; k <= 300; ++k) {
    const double t = 0.1 * k;
    f.predict(t, Vec2::Zero());
    f.update_acceleration(t, Vec2(0.05 * n01(rng), 0.05 * n01(rng)), Mat2::Identity() * 0.0025);
    std::vector<NeighbourObservation> obs;
    for (const Vec2& q : nb) {
      NeighbourObservation o;
      o.p = q;
      o.R = Mat2::Identity() * 0.25;
      o.z = q - self + Vec2(0.5 * n01(rng), 0.5 * n01(rng));
      obs.push_back(o);
    }
    EXPECT_EQ(f.update_neighbours(t, obs).status, MrseStatus::Applied);
  }
  EXPECT_LT((f.state().head<2>() - self).norm(), 0.3);
  EXPECT_LT(f.covariance()(0, 0), 0.05);
}

TEST(SelfPosition, ObservationFromABankTrackUsesItsPrior) {
  NeighbourBank bank;
  bank.update_position(4, 0.0, Vec2(10.0, 0.0), Mat2::Identity() * 0.01);
  bank.update_velocity(4, 0.0, Vec2(1.0, 0.0), Mat2::Identity() * 0.01);
  bank.predict(1.0);
  const Track& tr = bank.track(4);
  const NeighbourObservation o = observation_from_track(tr, Vec2(10.5, 0.0), Mat2::Identity());
  EXPECT_EQ(o.id, 4);
  EXPECT_TRUE(o.p == tr.x.head<2>());
  EXPECT_TRUE((o.p_cov == tr.P.topLeftCorner<2, 2>()));
  EXPECT_TRUE(o.v == tr.x.segment<2>(2));
  EXPECT_GT(o.p(0), 10.0);  // predicted forward by its velocity
}

TEST(EnhancedMrse, IsCopyableWithIndependentState) {
  EnhancedMrse a;
  a.predict(0.1, Vec2(1, 0));
  EnhancedMrse b = a;
  b.update_position(0.2, Vec2(5, 5), Mat2::Identity());
  EXPECT_DOUBLE_EQ(a.stamp(), 0.1);
  EXPECT_NE(a.state()(0), b.state()(0));
}

TEST(EnhancedMrse, RejectsBadInput) {
  EnhancedMrse f;
  f.predict(1.0, Vec2::Zero());
  EXPECT_THROW(f.predict(0.5), std::invalid_argument);  // negative dt
  EXPECT_THROW(f.update_position(2.0, Vec2(NAN, 0), Mat2::Identity()), std::invalid_argument);
  EXPECT_THROW(f.update_acceleration(2.0, Vec2(0, 0), -Mat2::Identity()), std::invalid_argument);
  EXPECT_THROW(f.set_input(Vec2(0, INFINITY)), std::invalid_argument);
  EnhancedMrseParams p;
  p.tau = 0.0;
  EXPECT_THROW(EnhancedMrse{p}, std::invalid_argument);
}

// reset's P0 must be a covariance: an indefinite or clearly non-symmetric one would make the
// next update's innovation covariance wrong (with P0 = -I a position update was APPLIED with
// NIS = -63.6). Both filters check it; a singular PSD P0 (exactly known state) is fine.
template <typename Filter>
void expect_reset_checks_p0() {
  Filter f;
  const auto message = [&](const Mat6& P0) {
    try {
      f.reset(0.0, Vec6::Zero(), P0);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string want = "P0: must be symmetric positive semi-definite, got ";
  EXPECT_EQ(message(-Mat6::Identity()).rfind(want + "smallest eigenvalue -1", 0), 0u)
      << message(-Mat6::Identity());
  Mat6 asym = Mat6::Identity();
  asym(0, 1) = 5.0;
  EXPECT_EQ(message(asym).rfind(want + "entries (0, 1) = 5", 0), 0u) << message(asym);
  // Symmetric with positive diagonal, yet indefinite (eigenvalues 1 +- 2): the diagonal alone
  // would not catch it.
  Mat6 indef = Mat6::Identity();
  indef(2, 3) = indef(3, 2) = 2.0;
  EXPECT_EQ(message(indef).rfind(want + "smallest eigenvalue", 0), 0u) << message(indef);
  Mat6 nan = Mat6::Identity();
  nan(4, 4) = NAN;
  EXPECT_EQ(message(nan).rfind("P0: must be finite", 0), 0u) << message(nan);
  // A rejected reset leaves the filter as it was.
  EXPECT_EQ(f.covariance(), Filter().covariance());
  // Accepted: zero, singular PSD (rank one), and a correlated SPD matrix.
  EXPECT_EQ(message(Mat6::Zero()), "");
  const Vec6 u = (Vec6() << 1, 2, 0, -1, 0.5, 3).finished();
  EXPECT_EQ(message(u * u.transpose()), "");
  EXPECT_EQ(f.covariance(), u * u.transpose());
  Mat6 spd = Mat6::Identity() * 2.0;
  spd(0, 2) = spd(2, 0) = 1.0;
  EXPECT_EQ(message(spd), "");
}

TEST(EnhancedMrse, ResetRejectsAP0ThatIsNotACovariance) {
  expect_reset_checks_p0<EnhancedMrse>();
}

TEST(VelocityMrse, ResetRejectsAP0ThatIsNotACovariance) {
  expect_reset_checks_p0<VelocityMrse>();
}

TEST(VelocityMrse, RecoversAConstantVelocityFromNeighbourDifferences) {
  VelocityMrseParams p;
  VelocityMrse f(p);
  const Vec2 v_self(4.0, 1.0), v_nb(3.0, 0.0);
  for (int k = 1; k <= 100; ++k) {
    const double t = 0.1 * k;
    const Vec2 self = v_self * t, nb = Vec2(10, 0) + v_nb * t;
    NeighbourObservation o;
    o.id = 7;
    o.p = nb;
    o.v = v_nb;
    o.z = nb - self;
    o.R = Mat2::Identity() * 1e-4;
    f.update_neighbours(t, {o});
  }
  EXPECT_NEAR((f.state().segment<2>(2) - v_self).norm(), 0.0, 0.05);
}

TEST(Fusion, LambdaEstimateHandComputed) {
  // (100/200) * (150 / (1.5 * 200)) = 0.5 * 0.5
  EXPECT_DOUBLE_EQ(lambda_estimate(100, 200, 150, 1.5), 0.25);
  EXPECT_DOUBLE_EQ(lambda_estimate(200, 200, 400, 2.0), 1.0);
  EXPECT_DOUBLE_EQ(lambda_estimate(0, 200, 0, 2.0), 0.0);
  // no features is no confidence even when the age term overflows (0 * inf had been NaN)
  EXPECT_EQ(lambda_estimate(0, 200, 1e308, 1e-3), 0.0);
  EXPECT_THROW(lambda_estimate(10, 0, 1, 1), std::invalid_argument);
  EXPECT_THROW(lambda_estimate(10, 200, -1, 1), std::invalid_argument);
  EXPECT_THROW(lambda_estimate(NAN, 200, 1, 1), std::invalid_argument);
}

TEST(Fusion, LambdaMovesAtRateQAndStopsAtLambdaE) {
  EXPECT_DOUBLE_EQ(lambda_step(1.0, 0.2, 0.5, 0.1), 0.95);
  EXPECT_DOUBLE_EQ(lambda_step(0.22, 0.2, 0.5, 0.1), 0.2);  // stops, no overshoot
  EXPECT_DOUBLE_EQ(lambda_step(0.2, 0.9, 0.5, 0.1), 0.25);
  EXPECT_DOUBLE_EQ(lambda_step(0.5, 0.5, 0.5, 0.1), 0.5);
  EXPECT_DOUBLE_EQ(lambda_step(0.98, 3.0, 0.5, 0.1), 1.0);  // clipped to [0, 1]
  EXPECT_THROW(lambda_step(0.5, 0.5, 0.5, -0.1), std::invalid_argument);
  EXPECT_THROW(lambda_step(0.5, 0.5, 0.0, 0.1), std::invalid_argument);
}

TEST(Fusion, FollowsVioIncrementsAtFullConfidenceAndMrseWhenVioFails) {
  AdaptiveFusionParams p;
  p.initial_age_average = 2.0;
  p.age_average_time = 1e9;
  AdaptiveFusion f(p);
  Vec6 mrse = Vec6::Zero();
  VioFrame vio;
  vio.count = 200;
  vio.age_sum = 400.0;  // mean age 2 s = t_A: lambda_e = 1
  FusedState s = f.step(0.0, vio, mrse);
  for (int k = 1; k <= 10; ++k) {
    vio.p = Vec2(0.5 * k, 0.0);
    mrse(0) = 0.4 * k;
    s = f.step(0.1, vio, mrse);
  }
  EXPECT_DOUBLE_EQ(s.lambda, 1.0);
  EXPECT_NEAR(s.p(0), 5.0, 1e-12);
  vio.ok = false;
  vio.p = Vec2(NAN, NAN);
  for (int k = 11; k <= 20; ++k) {
    mrse(0) = 0.4 * k;
    s = f.step(0.1, vio, mrse);
  }
  EXPECT_NEAR(s.lambda, 0.5, 1e-12);  // fell at q = 0.5 / s for 1 s
  EXPECT_DOUBLE_EQ(s.lambda_e, 0.0);
  EXPECT_NEAR(s.p(0), 5.0 + 4.0, 1e-12);  // MRSE increments while VIO is failed
  EXPECT_THROW(f.step(-0.1, vio, mrse), std::invalid_argument);
  vio.ok = true;
  vio.p = Vec2::Zero();
  vio.count = 201;
  EXPECT_THROW(f.step(0.1, vio, mrse), std::invalid_argument);
  AdaptiveFusionParams bad;
  bad.max_features = 0.0;
  EXPECT_THROW(AdaptiveFusion{bad}, std::invalid_argument);
}

}  // namespace
}  // namespace swarmfly
