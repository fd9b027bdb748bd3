// Behaviour of the neighbour filter bank (eq:model .. eq:pred), mirrored in
// tests/python/test_filters.py.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <random>

#include "swarmfly/neighbour_bank.hpp"

using namespace swarmfly;

namespace {
Mat2 iso(double var) {
  return Mat2::Identity() * var;
}

bool spd(const Mat6& P) {
  if ((P - P.transpose()).cwiseAbs().maxCoeff() > 1e-12) return false;
  Eigen::SelfAdjointEigenSolver<Mat6> es(P);
  return es.eigenvalues().minCoeff() > 0.0;
}
}  // namespace

TEST(Kalman, TransitionMatchesPaper) {
  const double dt = 0.3;
  const Mat6 A = transition(dt);
  EXPECT_DOUBLE_EQ(A(0, 2), dt);
  EXPECT_DOUBLE_EQ(A(0, 4), dt * dt / 2);
  EXPECT_DOUBLE_EQ(A(2, 4), dt);
  EXPECT_DOUBLE_EQ(A(1, 3), dt);
  EXPECT_DOUBLE_EQ(A(0, 1), 0.0);
  EXPECT_DOUBLE_EQ(A.trace(), 6.0);
}

TEST(Kalman, StructuredPredictEqualsDenseFormula) {
  std::mt19937 gen(3);
  std::normal_distribution<double> n01;
  Mat6 M;
  for (int i = 0; i < 36; ++i) M.data()[i] = n01(gen);
  Mat6 P = M * M.transpose() + Mat6::Identity();
  Vec6 x;
  for (int i = 0; i < 6; ++i) x(i) = n01(gen);
  const Vec6 q = (Vec6() << 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).finished();
  const double dt = 0.137;
  const Mat6 A = transition(dt);
  const Vec6 x_ref = A * x;
  const Mat6 P_ref = A * P * A.transpose() + Mat6(q.asDiagonal()) * dt;
  predict(x, P, q, dt);
  EXPECT_LT((x - x_ref).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((P - P_ref).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(Kalman, PredictAndCorrectKeepPExactlySymmetricAndThePriorIsPredictsBlock) {
  // predict reads only the lower blocks of P, so it relies on P being exactly symmetric;
  // predict and correct must hand it on exactly symmetric. The stack's prior at a stamp
  // (predicted_position_covariance) must be bit for bit predict's position block.
  std::mt19937 gen(11);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const Vec6 q = (Vec6() << 0.01, 0.02, 0.1, 0.2, 2.0, 1.5).finished();
  for (int trial = 0; trial < 200; ++trial) {
    Mat6 M;
    for (int i = 0; i < 36; ++i) M.data()[i] = n01(gen) * std::pow(10.0, 2.0 * u01(gen) - 1.0);
    Mat6 P = M * M.transpose() + 0.01 * Mat6::Identity();
    P = (0.5 * (P + P.transpose())).eval();
    Vec6 x;
    for (int i = 0; i < 6; ++i) x(i) = n01(gen);
    for (int k = 0; k < 5; ++k) {
      const double dt = 0.2 * u01(gen);
      const Mat2 prior = predicted_position_covariance(P, q, dt);
      predict(x, P, q, dt);
      ASSERT_TRUE(P == P.transpose()) << "predict, trial " << trial;
      ASSERT_TRUE(prior == Mat2(P.topLeftCorner<2, 2>())) << "prior, trial " << trial;
      Mat2 R;
      R << 0.3 + u01(gen), 0.1 * n01(gen), 0.0, 0.3 + u01(gen);
      R(1, 0) = R(0, 1);
      const Vec2 z(n01(gen), n01(gen));
      const Observed rows = k % 2 == 0 ? Observed::Position : Observed::Velocity;
      correct(x, P, rows, innovation(x, P, rows, z, R));
      ASSERT_TRUE(P == P.transpose()) << "correct, trial " << trial;
    }
  }
}

TEST(Kalman, QIsARateAddedPerPredictionARectangleRuleOfContinuousWhiteNoise) {
  // predict adds diag(q) dt at the end of each interval: n predictions over T from P = 0 give
  // sum_k Phi(T - k h) diag(q) h Phi(T - k h)^T (h = T / n), a right-rectangle rule of the
  // continuous white-noise integral int_0^T Phi(s) diag(q) Phi(s)^T ds. So the result depends
  // on the split (by O(h)) unless only q_x is set, and tends to the integral as n grows.
  const Vec6 q = (Vec6() << 0.01, 0.02, 0.1, 0.2, 2.0, 1.0).finished();
  const double T = 1.0;
  auto phi = [](double s) {
    Mat6 A = Mat6::Identity();
    for (int a = 0; a < 2; ++a) {
      A(a, 2 + a) = s;
      A(a, 4 + a) = 0.5 * s * s;
      A(2 + a, 4 + a) = s;
    }
    return A;
  };
  auto predicted = [&](int n) {
    Vec6 x = Vec6::Zero();
    Mat6 P = Mat6::Zero();
    for (int k = 0; k < n; ++k) predict(x, P, q, T / n);
    return P;
  };
  for (int n : {1, 10}) {
    const double h = T / n;
    Mat6 sum = Mat6::Zero();
    for (int k = 1; k <= n; ++k)
      sum += phi(T - k * h) * Mat6(q.asDiagonal()) * h * phi(T - k * h).transpose();
    EXPECT_LT((predicted(n) - sum).cwiseAbs().maxCoeff(), 1e-12) << n;
  }
  // The continuous integral, per axis (q_p, q_v, q_a): pp = q_p T + q_v T^3/3 + q_a T^5/20,
  // vv = q_v T + q_a T^3/3, pa = q_a T^3/6.
  const double cpp = q(0) * T + q(2) * T * T * T / 3 + q(4) * std::pow(T, 5) / 20;
  const double cvv = q(2) * T + q(4) * T * T * T / 3, cpa = q(4) * T * T * T / 6;
  double err_prev = 1e300;
  for (int n : {1, 10, 100, 1000}) {
    const Mat6 P = predicted(n);
    const double err = std::abs(P(0, 0) - cpp) + std::abs(P(2, 2) - cvv) + std::abs(P(0, 4) - cpa);
    EXPECT_LT(err, err_prev) << n;
    err_prev = err;
    if (n == 1000) {
      EXPECT_LT(err, 2e-3 * (cpp + cvv + cpa));
    }
  }
  // Position noise alone: no propagation within the interval, so the split does not matter.
  Vec6 qx = Vec6::Zero();
  qx(0) = 0.5;
  Vec6 x1 = Vec6::Zero(), x2 = Vec6::Zero();
  Mat6 P1 = Mat6::Zero(), P2 = Mat6::Zero();
  predict(x1, P1, qx, 1.0);
  for (int i = 0; i < 10; ++i) predict(x2, P2, qx, 0.1);
  EXPECT_NEAR(P1(0, 0), 0.5, 1e-12);
  EXPECT_NEAR(P2(0, 0), 0.5, 1e-12);
}

namespace {
// predict() as it was first written (kept here as the reference of its faster form): M = A P
// by position_rows_AP and two block rows into a temporary, then M A^T column blocks.
void predict_two_pass(Vec6& x, Mat6& P, const Vec6& q, double dt) {
  detail::apply_transition_rows<double>(x, dt);
  const double h = dt, h2 = 0.5 * dt * dt;
  Mat6 M;
  M.middleRows<2>(0) = detail::position_rows_AP<double>(P, h, h2);
  M.middleRows<2>(2) = P.middleRows<2>(2) + h * P.middleRows<2>(4);
  M.middleRows<2>(4) = P.middleRows<2>(4);
  P.leftCols<2>() = M.leftCols<2>() + (h * M.middleCols<2>(2) + h2 * M.rightCols<2>());
  P.middleCols<2>(2) = M.middleCols<2>(2) + h * M.rightCols<2>();
  P.rightCols<2>() = M.rightCols<2>();
  for (int i = 0; i < 6; ++i) P(i, i) += q(i) * dt;
  detail::mirror_lower(P);
}
}  // namespace

TEST(Kalman, PredictIsBitForBitTheTwoPassForm) {
  // The column-at-a-time predict must give the very doubles of the two-pass form (the
  // closed loop's outputs are pinned bit for bit), also for a P that is not exactly
  // symmetric (a track created from a measurement R within the 1e-9 symmetry tolerance).
  std::mt19937 gen(5);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (int trial = 0; trial < 500; ++trial) {
    Mat6 L;
    for (int i = 0; i < 36; ++i) L.data()[i] = n01(gen) * std::pow(10.0, 2.0 * u01(gen) - 1.0);
    Mat6 P = L * L.transpose();
    if (trial % 3 == 0) P(1, 0) += 1e-10 * P(0, 0);
    Vec6 x, q;
    for (int i = 0; i < 6; ++i) {
      x(i) = 10.0 * n01(gen);
      q(i) = u01(gen);
    }
    const double dt = trial % 7 == 0 ? 0.0 : 0.3 * u01(gen);
    Vec6 x_ref = x;
    Mat6 P_ref = P;
    predict_two_pass(x_ref, P_ref, q, dt);
    predict(x, P, q, dt);
    ASSERT_TRUE(x == x_ref) << "trial " << trial;
    ASSERT_TRUE(P == P_ref) << "trial " << trial;
  }
}

TEST(Bank, PredictTrackThenUpdateIsBitForBitUpdateAlone) {
  // predict_track_unchecked gives the prior the onboard stack reads; the update after it must
  // be bit for bit the update alone, and the prior the position block
  // predicted_position_covariance computes without touching the track.
  std::mt19937 gen(9);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  NeighbourBank a, b;
  double t = 0.0;
  for (int k = 0; k < 300; ++k) {
    t += 0.05 * u01(gen);
    const std::int64_t id = k % 3;
    const Observed rows = k % 4 == 3 ? Observed::Velocity : Observed::Position;
    // Static neighbours at (id, 2 id): positions there, velocities about zero.
    const double c = rows == Observed::Position ? static_cast<double>(id) : 0.0;
    const Vec2 z(c + 0.1 * n01(gen), 2.0 * c + 0.1 * n01(gen));
    const Mat2 R = iso(0.01 + 0.05 * u01(gen));
    if (const Track* tr = a.find(id)) {
      const Track before = *tr;
      const Track& prior = a.predict_track_unchecked(tr, t);
      ASSERT_EQ(&prior, tr);
      ASSERT_EQ(prior.t, t);
      const Mat2 C =
          predicted_position_covariance(before.P, a.params().process_noise, t - before.t);
      ASSERT_TRUE(C == Mat2(prior.P.topLeftCorner<2, 2>())) << "k " << k;
    }
    const UpdateResult ra = a.update_unchecked(id, t, rows, z, R, a.find(id));
    const UpdateResult rb = b.update_unchecked(id, t, rows, z, R);
    ASSERT_EQ(ra.status, rb.status) << "k " << k;
    const Track& ta = a.track(id);
    const Track& tb = b.track(id);
    ASSERT_TRUE(ta.x == tb.x && ta.P == tb.P && ta.t == tb.t) << "k " << k;
  }
  EXPECT_GT(a.stats().updates, 200u);
}

TEST(Bank, TrackCreatedOnFirstPositionNotOnVelocity) {
  NeighbourBank bank;
  EXPECT_EQ(bank.update_velocity(4, 0.0, Vec2(1, 0), iso(0.1)).status, UpdateStatus::NoTrack);
  EXPECT_EQ(bank.size(), 0u);
  EXPECT_EQ(bank.update_position(4, 0.0, Vec2(3, 4), iso(0.5)).status, UpdateStatus::Created);
  ASSERT_TRUE(bank.contains(4));
  EXPECT_EQ(bank.track(4).x.head<2>(), Vec2(3, 4));
  EXPECT_EQ(bank.track(4).x.tail<4>(), Eigen::Vector4d::Zero());
  EXPECT_DOUBLE_EQ(bank.track(4).P(0, 0), 0.5);
  EXPECT_EQ(bank.stats().no_track, 1u);
  EXPECT_THROW(bank.track(5), std::out_of_range);
}

TEST(Bank, ConvergesToConstantVelocityTruth) {
  NeighbourFilterParams p;  // process noise matched to a constant-velocity truth
  p.process_noise << 1e-4, 1e-4, 1e-3, 1e-3, 1e-3, 1e-3;
  NeighbourBank bank(p);
  std::mt19937 gen(11);
  std::normal_distribution<double> noise(0.0, 0.3);
  const Vec2 v(4.0, -1.5), p0(10.0, 5.0);
  for (int k = 0; k <= 300; ++k) {
    const double t = 0.1 * k;
    const Vec2 truth = p0 + v * t;
    bank.update_position(1, t, truth + Vec2(noise(gen), noise(gen)), iso(0.09));
  }
  const Track& tr = bank.track(1);
  // Within 3 sigma of the filter's own covariance, and that sigma is small.
  for (int i = 0; i < 2; ++i) {
    EXPECT_LT(std::sqrt(tr.P(2 + i, 2 + i)), 0.15);
    EXPECT_NEAR(tr.x(2 + i), v(i), 3 * std::sqrt(tr.P(2 + i, 2 + i)));
    EXPECT_NEAR(tr.x(i), p0(i) + v(i) * 30.0, 3 * std::sqrt(tr.P(i, i)));
  }
  EXPECT_TRUE(spd(tr.P));
}

TEST(Bank, VelocityUpdatesKeepTrackDuringPositionDropoutThenTimeout) {
  NeighbourFilterParams p;
  p.timeout = 1.0;
  NeighbourBank bank(p);
  bank.update_position(2, 0.0, Vec2(0, 0), iso(0.1));
  for (int k = 1; k <= 9; ++k) {
    EXPECT_EQ(bank.update_velocity(2, 0.1 * k, Vec2(5, 0), iso(0.01)).status,
              UpdateStatus::Applied);
  }
  bank.predict(0.95);
  ASSERT_TRUE(bank.contains(2));
  EXPECT_GT(bank.track(2).x(0), 1.0);  // velocity updates moved the track forward
  EXPECT_NEAR(bank.track(2).x(2), 5.0, 0.2);
  bank.predict(1.05);  // > timeout since the last position
  EXPECT_FALSE(bank.contains(2));
  EXPECT_EQ(bank.stats().dropped, 1u);
}

TEST(Bank, TenSigmaOutlierIsGated) {
  NeighbourBank bank;
  for (int k = 0; k < 20; ++k) bank.update_position(3, 0.1 * k, Vec2(1, 1), iso(0.04));
  const Vec6 before = bank.track(3).x;
  const UpdateResult r = bank.update_position(3, 2.0, Vec2(1 + 10 * 0.2 * 3, 1), iso(0.04));
  EXPECT_EQ(r.status, UpdateStatus::Gated);
  EXPECT_GT(r.nis, chi2_2dof_quantile(0.9999));
  EXPECT_EQ(bank.stats().gated, 1u);
  EXPECT_LT((bank.track(3).x.head<2>() - before.head<2>()).norm(), 1e-3);
}

TEST(Bank, OutOfOrderMeasurementIsRejectedAndStateUnchanged) {
  NeighbourBank bank;
  bank.update_position(5, 0.0, Vec2(0, 0), iso(0.1));
  bank.update_position(5, 1.0, Vec2(1, 0), iso(0.1));
  const Vec6 x = bank.track(5).x;
  const Mat6 P = bank.track(5).P;
  EXPECT_EQ(bank.update_position(5, 0.5, Vec2(100, 100), iso(0.1)).status,
            UpdateStatus::OutOfOrder);
  EXPECT_EQ(bank.track(5).x, x);
  EXPECT_EQ(bank.track(5).P, P);
  EXPECT_EQ(bank.stats().rejected, 1u);
}

TEST(Bank, LateVelocityIsRetrodictedToTheTracksStamp) {
  // A velocity stamped before its track (a message whose latency spans a predict) is applied
  // at the track's stamp as a measurement of v - lag a, with diag(q_v + lag^2 q_a) lag added
  // to R: the result is the dense Kalman update with that H and R.
  NeighbourFilterParams prm;
  prm.gate_probability.reset();
  prm.timeout = 0.3;
  NeighbourBank bank(prm);
  bank.update_position(5, 0.0, Vec2(0, 0), iso(0.1));
  bank.update_velocity(5, 0.1, Vec2(2, 1), iso(0.2));
  bank.update_position(5, 0.25, Vec2(0.6, 0.2), iso(0.1));
  bank.predict(0.5);
  const Vec6 x = bank.track(5).x;
  const Mat6 P = bank.track(5).P;
  const double lag = 0.2;
  const Vec2 z(3.0, -1.0);
  const UpdateResult r = bank.update_velocity(5, 0.5 - lag, z, iso(0.05));
  EXPECT_EQ(r.status, UpdateStatus::Applied);
  EXPECT_EQ(bank.stats().late, 1u);
  EXPECT_EQ(bank.track(5).t, 0.5);
  Eigen::Matrix<double, 2, 6> H = Eigen::Matrix<double, 2, 6>::Zero();
  H(0, 2) = H(1, 3) = 1.0;
  H(0, 4) = H(1, 5) = -lag;
  Mat2 R = iso(0.05);
  R(0, 0) += (prm.process_noise(2) + lag * lag * prm.process_noise(4)) * lag;
  R(1, 1) += (prm.process_noise(3) + lag * lag * prm.process_noise(5)) * lag;
  const Mat2 S = H * P * H.transpose() + R;
  const Eigen::Matrix<double, 6, 2> K = P * H.transpose() * S.inverse();
  const Vec2 nu = z - H * x;
  EXPECT_NEAR(r.nis, nu.dot(S.inverse() * nu), 1e-12);
  EXPECT_LT((bank.track(5).x - (x + K * nu)).norm(), 1e-12);
  EXPECT_LT((bank.track(5).P - (P - K * H * P)).norm(), 1e-12);
  // Later than max_velocity_lag: rejected, as any late position.
  EXPECT_EQ(bank.update_velocity(5, 0.5 - prm.max_velocity_lag - 0.05, z, iso(0.05)).status,
            UpdateStatus::OutOfOrder);
  EXPECT_EQ(bank.stats().rejected, 1u);
}

TEST(Bank, SameStampMeasurementsAreAppliedSequentially) {
  NeighbourBank a, b;
  for (NeighbourBank* bank : {&a, &b}) bank->update_position(1, 0.0, Vec2(0, 0), iso(1.0));
  a.update_position(1, 0.5, Vec2(1, 0), iso(0.2));
  a.update_velocity(1, 0.5, Vec2(2, 0), iso(0.3));
  b.update_velocity(1, 0.5, Vec2(2, 0), iso(0.3));
  b.update_position(1, 0.5, Vec2(1, 0), iso(0.2));
  // Sequential linear updates with independent noise commute (information adds up).
  EXPECT_LT((a.track(1).x - b.track(1).x).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(a.stats().updates, 2u);
}

TEST(Bank, CovarianceStaysSymmetricPositiveDefinite) {
  NeighbourFilterParams p;
  p.gate_probability.reset();
  p.timeout = 1e9;
  NeighbourBank bank(p);
  std::mt19937 gen(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  double t = 0.0;
  bank.update_position(9, t, Vec2(0, 0), iso(1e-6));
  for (int k = 0; k < 5000; ++k) {
    t += u(gen) < 0.1 ? 0.0 : 0.5 * u(gen);
    const double var = std::pow(10.0, -6.0 + 8.0 * u(gen));
    Mat2 R;
    R << var, 0.3 * var, 0.3 * var, 2 * var;
    if (u(gen) < 0.5)
      bank.update_position(9, t, Vec2(u(gen), u(gen)), R);
    else
      bank.update_velocity(9, t, Vec2(u(gen), u(gen)), R);
    ASSERT_TRUE(spd(bank.track(9).P)) << "step " << k;
  }
}

TEST(Bank, BadInputThrowsNamingTheField) {
  NeighbourBank bank;
  auto msg = [](auto&& fn) {
    try {
      fn();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no throw");
  };
  EXPECT_EQ(msg([&] { bank.update_position(1, NAN, Vec2(0, 0), iso(1)); }).rfind("t:", 0), 0u);
  EXPECT_EQ(msg([&] { bank.update_position(1, 0, Vec2(NAN, 0), iso(1)); }).rfind("z:", 0), 0u);
  Mat2 nonsym;
  nonsym << 1, 0.5, 0.2, 1;
  EXPECT_EQ(msg([&] { bank.update_position(1, 0, Vec2(0, 0), nonsym); }).rfind("R:", 0), 0u);
  EXPECT_EQ(msg([&] { bank.update_position(1, 0, Vec2(0, 0), -iso(1)); }).rfind("R:", 0), 0u);
  bank.predict(2.0);
  EXPECT_EQ(msg([&] { bank.predict(1.0); }).rfind("t:", 0), 0u);
  NeighbourFilterParams p;
  p.timeout = -1;
  EXPECT_EQ(msg([&] { NeighbourBank b(p); }).rfind("timeout:", 0), 0u);
  p = {};
  p.gate_probability = 1.5;  // 1 is no gate (AGateProbabilityOfOneIsNoGate)
  EXPECT_EQ(msg([&] { NeighbourBank b(p); }).rfind("gate_probability:", 0), 0u);
}

TEST(Replay, EqualsStepByStepBank) {
  std::mt19937 gen(8);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const std::size_t n = 400;
  std::vector<double> t(n), z(2 * n), R(4 * n);
  std::vector<std::int64_t> id(n);
  std::vector<std::int8_t> kind(n);
  double tt = 0;
  for (std::size_t i = 0; i < n; ++i) {
    tt += 0.05 * u(gen);
    t[i] = tt;
    id[i] = static_cast<std::int64_t>(u(gen) * 3);
    kind[i] = u(gen) < 0.3 ? 1 : 0;
    z[2 * i] = u(gen);
    z[2 * i + 1] = u(gen);
    R[4 * i] = R[4 * i + 3] = 0.1 + u(gen);
    R[4 * i + 1] = R[4 * i + 2] = 0.01;
  }
  std::vector<double> state(6 * n);
  const BankStats stats =
      replay({}, n, t.data(), id.data(), kind.data(), z.data(), R.data(), {state.data()});
  NeighbourBank bank;
  for (std::size_t i = 0; i < n; ++i) {
    Mat2 Ri;
    Ri << R[4 * i], R[4 * i + 1], R[4 * i + 2], R[4 * i + 3];
    bank.update(id[i], t[i], kind[i] ? Observed::Velocity : Observed::Position,
                Vec2(z[2 * i], z[2 * i + 1]), Ri);
    if (bank.contains(id[i])) {
      for (int j = 0; j < 6; ++j) EXPECT_EQ(state[6 * i + j], bank.track(id[i]).x(j));
    }
  }
  EXPECT_EQ(stats.updates, bank.stats().updates);
  kind[7] = 3;
  EXPECT_THROW(replay({}, n, t.data(), id.data(), kind.data(), z.data(), R.data(), {}),
               std::invalid_argument);
}
