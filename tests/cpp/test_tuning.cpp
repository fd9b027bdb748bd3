#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>

#include "swarmfly/mrse.hpp"
#include "swarmfly/neighbour_bank.hpp"
#include "swarmfly/tuning.hpp"

namespace swarmfly {
namespace {

// Gaussian runs of exactly the neighbour model, position measured every dt.
TuningData gaussian_runs(const Vec6& q, const Vec2& r, int runs, int steps, double dt,
                         const Vec6& p0, unsigned seed) {
  std::mt19937_64 gen(seed);
  std::normal_distribution<double> n01;
  TuningData d;
  d.run_offsets.push_back(0);
  const Mat6 A = transition(dt);
  for (int k = 0; k < runs; ++k) {
    Vec6 x;
    for (int i = 0; i < 6; ++i) x(i) = (i < 2 ? 5.0 : std::sqrt(p0(i))) * n01(gen);
    for (int s = 0; s < steps; ++s) {
      if (s > 0) {
        x = A * x;
        for (int i = 0; i < 6; ++i) x(i) += std::sqrt(q(i) * dt) * n01(gen);
      }
      d.t.push_back(s * dt);
      d.kind.push_back(0);
      d.z.push_back(x(0) + std::sqrt(r(0)) * n01(gen));
      d.z.push_back(x(1) + std::sqrt(r(1)) * n01(gen));
      const double R[4] = {r(0), 0.0, 0.0, r(1)};
      d.R.insert(d.R.end(), R, R + 4);
      for (int i = 0; i < 6; ++i) d.truth.push_back(x(i));
    }
    d.run_offsets.push_back(d.t.size());
  }
  return d;
}

TEST(Chi2, QuantilesMatchClosedFormsAndTables) {
  // chi2(2) has the closed form -2 log(1 - p) (kalman.hpp's gate quantile).
  for (double p : {0.025, 0.5, 0.95, 0.9999})
    EXPECT_NEAR(chi2_quantile(p, 2.0), chi2_2dof_quantile(p), 1e-10 * chi2_2dof_quantile(p));
  EXPECT_NEAR(chi2_quantile(0.975, 1.0), 5.023886187314888, 1e-9);  // standard table
  EXPECT_NEAR(chi2_quantile(0.95, 10.0), 18.307038053275146, 1e-9);
  EXPECT_NEAR(chi2_quantile(0.025, 10.0), 3.246972780236841, 1e-9);
  EXPECT_THROW(chi2_quantile(1.0, 3.0), std::invalid_argument);
  EXPECT_THROW(chi2_quantile(0.5, 0.0), std::invalid_argument);
}

TEST(Chi2, LogMomentsMatchDigammaClosedForms) {
  const double gamma = 0.57721566490153286;
  const double pi = 3.14159265358979324;
  EXPECT_NEAR(log_chi2_mean(2.0), -gamma + std::log(2.0), 1e-11);
  EXPECT_NEAR(log_chi2_var(2.0), pi * pi / 6.0, 1e-11);
  // psi(1/2) = -gamma - 2 log 2, psi'(1/2) = pi^2 / 2.
  EXPECT_NEAR(log_chi2_mean(1.0), -gamma - std::log(2.0), 1e-11);
  EXPECT_NEAR(log_chi2_var(1.0), pi * pi / 2.0, 1e-11);
  // psi(3/2) = psi(1/2) + 2.
  EXPECT_NEAR(log_chi2_mean(3.0), -gamma - std::log(2.0) + 2.0, 1e-11);
}

TEST(TunerFilter, DoubleRunEqualsTheNeighbourBank) {
  const Vec6 q = (Vec6() << 0.02, 0.05, 0.1, 0.2, 1.0, 0.5).finished();
  const Vec2 r(0.25, 0.09);
  const Vec6 p0 = Vec6::Ones();
  const TuningData d = gaussian_runs(q, r, 1, 50, 0.1, p0, 3);
  NeighbourFilterParams bp;
  bp.process_noise = q;
  bp.initial_covariance = p0;
  bp.gate_probability.reset();
  std::vector<std::int64_t> ids(d.rows(), 7);
  struct {
    std::vector<double> state, covariance, nis;
  } rep{std::vector<double>(6 * d.rows()), std::vector<double>(36 * d.rows()),
        std::vector<double>(d.rows())};
  replay(bp, d.rows(), d.t.data(), ids.data(), d.kind.data(), d.z.data(), d.R.data(),
         {rep.state.data(), rep.covariance.data(), rep.nis.data(), nullptr});
  double theta[12];
  for (int i = 0; i < 6; ++i) theta[i] = std::log(q(i));
  theta[6] = std::log(r(0));
  theta[7] = std::log(r(1));
  for (int i = 8; i < 12; ++i) theta[i] = 0.0;
  int rows = 0;
  tuning_detail::run_filter<double>(NeighbourModel{}, d, 0, theta, p0, RModel::Diagonal,
                                    [&](const tuning_detail::StepView<double>& v) {
                                      for (int i = 0; i < 6; ++i)
                                        EXPECT_NEAR(v.x(i), rep.state[6 * v.row + i], 1e-9);
                                      for (int i = 0; i < 36; ++i)
                                        EXPECT_NEAR(v.P.data()[i], rep.covariance[36 * v.row + i],
                                                    1e-9);
                                      if (v.inn) {
                                        EXPECT_NEAR(v.inn->nis, rep.nis[v.row], 1e-9);
                                      }
                                      ++rows;
                                    });
  EXPECT_EQ(rows, 50);
}

TEST(TunerFilter, JetDerivativeMatchesFiniteDifference) {
  const Vec6 q = (Vec6() << 0.02, 0.05, 0.1, 0.2, 1.0, 0.5).finished();
  const TuningData d = gaussian_runs(q, Vec2(0.25, 0.09), 1, 40, 0.1, Vec6::Ones(), 4);
  // f(theta) = sum of log NEES_x over the run; its derivative by Jet and by differences.
  auto f = [&](auto* th) {
    using T = std::remove_pointer_t<decltype(th)>;
    T acc(0.0);
    tuning_detail::run_filter<T>(
        NeighbourModel{}, d, 0, th, Vec6::Ones(), RModel::Diagonal,
        [&](const tuning_detail::StepView<T>& v) {
          acc += log(tuning_detail::axis_nees(v.x, v.P, &d.truth[6 * v.row], 0));
        });
    return acc;
  };
  using J = ceres::Jet<double, 12>;
  J tj[12];
  double td[12];
  for (int i = 0; i < 12; ++i) {
    td[i] = i < 6 ? std::log(q(i)) : -1.0;
    tj[i] = J(td[i], i);
  }
  const J fj = f(tj);
  for (int i : {0, 2, 4, 6}) {
    const double h = 1e-6;
    double tp[12], tm[12];
    std::copy(td, td + 12, tp);
    std::copy(td, td + 12, tm);
    tp[i] += h;
    tm[i] -= h;
    const double fd = (f(tp) - f(tm)) / (2 * h);
    EXPECT_NEAR(fj.v[i], fd, 1e-5 * std::max(1.0, std::abs(fd))) << "parameter " << i;
  }
}

TEST(FocalModel, VelocityRelaxesToTheInputWithTimeConstantTau) {
  Vec6 x = Vec6::Zero();
  x(2) = 1.0;
  Mat6 P = Mat6::Zero();
  const Vec6 q = Vec6::Zero();
  const double tau = 0.5, dt = 0.1;
  focal_predict(x, P, q, dt, Vec2(3.0, -2.0), tau);
  const double ed = std::exp(-dt / tau);
  EXPECT_NEAR(x(2), ed * 1.0 + (1 - ed) * 3.0, 1e-11);
  EXPECT_NEAR(x(3), (1 - ed) * -2.0, 1e-11);
  EXPECT_NEAR(x(0), dt * 1.0, 1e-11);  // position uses the previous velocity (eq:focal_model)
  for (int k = 0; k < 200; ++k) focal_predict(x, P, q, dt, Vec2(3.0, -2.0), tau);
  EXPECT_NEAR(x(2), 3.0, 1e-9);
  EXPECT_NEAR(x(3), -2.0, 1e-9);
  // With e_d = 1 (tau -> infinity) the focal prediction is the neighbour prediction.
  Vec6 a = Vec6::LinSpaced(6, 0.5, 3.0), b = a;
  Mat6 Pa = Mat6::Identity(), Pb = Pa;
  const Vec6 qq = Vec6::Constant(0.3);
  focal_predict(a, Pa, qq, dt, Vec2::Zero(), 1e300);
  predict(b, Pb, qq, dt);
  EXPECT_LT((a - b).norm(), 1e-11);
  EXPECT_LT((Pa - Pb).norm(), 1e-11);
}

TEST(FocalModel, PredictionEqualsTheMrseTransitionAndInput) {
  // The tuner's templated focal prediction against the MRSE's A and B (eq:focal_model),
  // with the paper's A and with the consistent one (velocity_from_acceleration false).
  const double dt = 0.07, tau = 0.4;
  for (const bool vfa : {true, false}) {
    const Mat6 A = focal_transition(dt, tau, vfa);
    const Eigen::Matrix<double, 6, 2> B = focal_input(dt, tau);
    Vec6 x = Vec6::LinSpaced(6, -1.0, 2.0);
    Mat6 M = Mat6::Random();
    Mat6 P = M * M.transpose() + Mat6::Identity();
    const Vec6 q = Vec6::LinSpaced(6, 0.1, 0.6);
    const Vec2 u(1.5, -0.5);
    const Vec6 x_ref = A * x + B * u;
    const Mat6 P_ref = A * P * A.transpose() + Mat6(q.asDiagonal()) * dt;
    focal_predict(x, P, q, dt, u, tau, vfa);
    EXPECT_LT((x - x_ref).norm(), 1e-11) << "velocity_from_acceleration " << vfa;
    EXPECT_LT((P - P_ref).norm(), 1e-11) << "velocity_from_acceleration " << vfa;
  }
}

TEST(Tuner, GateRejectsOutliersAndKeepsTheResidualCount) {
  const Vec6 q = (Vec6() << 0.02, 0.05, 0.1, 0.2, 1.0, 0.5).finished();
  TuningData d = gaussian_runs(q, Vec2(0.25, 0.09), 4, 80, 0.1, Vec6::Ones(), 8);
  for (std::size_t i = 20; i < d.rows(); i += 37) d.z[2 * i] += 40.0;  // gross outliers
  NoiseParams p;
  p.process_noise = q;
  p.measurement_noise(0, 0) = 0.25;
  p.measurement_noise(0, 1) = 0.09;
  p.initial_covariance = Vec6::Ones();
  const ConsistencyStats open = evaluate_neighbour(d, p, RModel::Diagonal, 10, 0.95, 0.0);
  const ConsistencyStats gated = evaluate_neighbour(d, p, RModel::Diagonal, 10, 0.95, 0.9999);
  EXPECT_EQ(open.gated, 0);
  EXPECT_GE(gated.gated, 8);
  EXPECT_LT(gated.nees_mean, 0.2 * open.nees_mean);
  TuningOptions o;
  o.gate_probability = 0.9999;
  o.max_iterations = 5;
  const TuningResult res = tune_neighbour(d, p, o);  // the counts stay fixed: no failure
  EXPECT_TRUE(res.usable) << res.message;
}

TEST(Tuner, RecoversRFromATenTimesTooLowStart) {
  const Vec6 q = (Vec6() << 0.02, 0.05, 0.1, 0.2, 1.0, 0.5).finished();
  const Vec2 r(0.25, 0.09);
  const TuningData d = gaussian_runs(q, r, 24, 120, 0.1, Vec6::Ones(), 11);
  NoiseParams p;
  p.process_noise = 0.1 * q;
  p.measurement_noise.row(0) = 0.1 * r.transpose();
  p.initial_covariance = Vec6::Ones();
  TuningOptions o;
  const TuningResult res = tune_neighbour(d, p, o);
  EXPECT_TRUE(res.usable) << res.message;
  EXPECT_NEAR(res.tuned.measurement_noise(0, 0) / r(0), 1.0, 0.25);
  EXPECT_NEAR(res.tuned.measurement_noise(0, 1) / r(1), 1.0, 0.25);
  EXPECT_GT(res.after.nees_fraction_inside, res.before.nees_fraction_inside);
  EXPECT_LT(res.final_cost, res.initial_cost);
  // Unmeasured kinds are held at their initial value.
  EXPECT_EQ(res.tuned.measurement_noise(1, 0), 1.0);
}

TEST(Tuner, RejectsDataThatCannotBeTuned) {
  const Vec6 q = Vec6::Constant(0.1);
  TuningData good = gaussian_runs(q, Vec2(0.2, 0.2), 2, 30, 0.1, Vec6::Ones(), 5);
  const NoiseParams p;
  const TuningOptions o;
  TuningData none;
  none.run_offsets = {0};
  EXPECT_THROW(tune_neighbour(none, p, o), std::invalid_argument);
  TuningData nan = good;
  nan.z[7] = NAN;
  EXPECT_THROW(tune_neighbour(nan, p, o), std::invalid_argument);
  TuningData no_truth = good;
  no_truth.truth.clear();
  EXPECT_THROW(tune_neighbour(no_truth, p, o), std::invalid_argument);
  TuningData short_truth = good;
  short_truth.truth.resize(6 * 10);
  EXPECT_THROW(tune_neighbour(short_truth, p, o), std::invalid_argument);
  TuningData acc = good;
  acc.kind[5] = 2;  // the neighbour model has no acceleration rows
  EXPECT_THROW(tune_neighbour(acc, p, o), std::invalid_argument);
  TuningOptions long_burn = o;
  long_burn.burn_in = 1000;
  EXPECT_THROW(tune_neighbour(good, p, long_burn), std::invalid_argument);
  EXPECT_THROW(tune_focal(good, p, 0.5, o), std::invalid_argument);  // focal needs u
}

}  // namespace
}  // namespace swarmfly
