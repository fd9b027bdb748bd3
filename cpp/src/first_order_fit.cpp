#include "swarmfly/first_order_fit.hpp"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <memory>

#include "swarmfly/check.hpp"

namespace swarmfly {

void FirstOrderFitOptions::validate() const {
  if (min_equations < 3)
    fail("min_equations", "must be >= 3, got " + std::to_string(min_equations));
  if (!(min_reciprocal_condition > 0.0 && min_reciprocal_condition < 1.0))
    fail("min_reciprocal_condition", "must lie in (0, 1), got " + fmt(min_reciprocal_condition));
  if (max_iterations < 1)
    fail("max_iterations", "must be >= 1, got " + std::to_string(max_iterations));
  check_finite("q1_initial", q1_initial);
  check_finite("q2_initial", q2_initial);
}

namespace {

// One equation of the overdetermined system: v_e(k+1) - q1 v_e(k) - q2 v_d(k+1).
struct Eq_ve_Residual {
  double ve_next, ve, vd_next;
  template <typename T>
  bool operator()(const T* const q, T* residual) const {
    residual[0] = T(ve_next) - q[0] * T(ve) - q[1] * T(vd_next);
    return true;
  }
};

std::string series_name(const char* which, std::size_t series) {
  return std::string(which) + "[" + std::to_string(series) + "]";
}

}  // namespace

FirstOrderFit fit_first_order(const std::vector<VelocitySeries>& v_e,
                              const std::vector<VelocitySeries>& v_d,
                              const FirstOrderFitOptions& options) {
  options.validate();
  if (v_e.size() != v_d.size())
    fail("v_d", "must hold as many series as v_e (" + std::to_string(v_e.size()) + "), got " +
                    std::to_string(v_d.size()));
  if (v_e.empty()) fail("v_e", "needs at least one series");

  Eigen::Index m = 0;
  for (std::size_t j = 0; j < v_e.size(); ++j) {
    const std::string name_e = series_name("v_e", j);
    const std::string name_d = series_name("v_d", j);
    if (v_d[j].rows() != v_e[j].rows())
      fail(name_d, "must have as many samples as " + name_e + " (" + std::to_string(v_e[j].rows()) +
                       "), got " + std::to_string(v_d[j].rows()));
    if (v_e[j].rows() < 2)
      fail(name_e, "too short: a series needs at least 2 samples to give an equation, got " +
                       std::to_string(v_e[j].rows()));
    for (const auto* pair : {&v_e, &v_d}) {
      const VelocitySeries& s = (*pair)[j];
      for (Eigen::Index k = 0; k < s.rows(); ++k)
        for (int a = 0; a < 2; ++a)
          // At most 1e150 as every velocity of the core: 1e300 in v_d had been refused as
          // "v_e: all-zero regressor" (the other samples, scaled by it, underflowed).
          if (!within_magnitude(s(k, a)))
            fail(pair == &v_e ? name_e : name_d,
                 "must be finite and at most 1e150 in magnitude, sample " + std::to_string(k) +
                     " axis " + std::to_string(a) + " is " + fmt(s(k, a)));
    }
    m += 2 * (v_e[j].rows() - 1);
  }
  if (m < options.min_equations)
    fail("v_e", "too short: " + std::to_string(m) + " equations (both axes), need at least " +
                    std::to_string(options.min_equations));

  // The stacked system y = X [q1 q2]^T, in units of 2^e with 2^(e-1) <= max |sample| < 2^e.
  // eq:ve is homogeneous, so q1 and q2 do not depend on the units, and a power of two scales
  // every sample exactly (unless it falls below 2^-1022 of the largest). In the caller's units
  // the fit had depended on the scale: Ceres' absolute gradient tolerance (1e-16) stopped it
  // at q1 = 0.0885 instead of 0.800 for velocities of 1e-10 m/s and at once (q1 = q2 = 0)
  // below 1e-12, and at 1e155 the column norms overflowed (a NaN condition number).
  double big = 0.0;
  for (std::size_t j = 0; j < v_e.size(); ++j)
    big = std::max({big, v_e[j].cwiseAbs().maxCoeff(), v_d[j].cwiseAbs().maxCoeff()});
  int e = 0;
  if (big > 0.0) std::frexp(big, &e);
  Eigen::MatrixX2d X(m, 2);
  Eigen::VectorXd y(m);
  Eigen::Index r = 0;
  for (std::size_t j = 0; j < v_e.size(); ++j)
    for (Eigen::Index k = 0; k + 1 < v_e[j].rows(); ++k)
      for (int a = 0; a < 2; ++a, ++r) {
        X(r, 0) = std::ldexp(v_e[j](k, a), -e);
        X(r, 1) = std::ldexp(v_d[j](k + 1, a), -e);
        y(r) = std::ldexp(v_e[j](k + 1, a), -e);
      }

  // Identifiability. A constant input (one value of v_d over every equation) is refused
  // outright: q2 would then be identified only through the initial transient of v_e,
  // which no offline identification should rely on.
  const double vd0 = X(0, 1);
  if ((X.col(1).array() == vd0).all())
    fail("v_d", "constant input (every v_d sample equals " + fmt(std::ldexp(vd0, e)) +
                    "): q1 and q2 cannot be identified; excite the loop with a varying v_d");
  const Eigen::Vector2d col_norm = X.colwise().norm();
  if (!(col_norm.minCoeff() > 0.0))
    fail("v_e", "all-zero regressor: q1 and q2 cannot be identified");
  const Eigen::MatrixX2d Xs = X * col_norm.cwiseInverse().asDiagonal();
  const Eigen::JacobiSVD<Eigen::MatrixX2d> svd(Xs);
  const double rcond = svd.singularValues()(1) / svd.singularValues()(0);
  if (!(rcond > options.min_reciprocal_condition))
    fail("v_d", "the design matrix [v_e(k), v_d(k+1)] is rank deficient (reciprocal condition " +
                    fmt(rcond) + "): v_e is proportional to v_d, q1 and q2 cannot be separated");

  FirstOrderFit fit;
  fit.n_equations = static_cast<int>(m);
  fit.n_series = static_cast<int>(v_e.size());
  fit.reciprocal_condition = rcond;

  // Closed form: Householder QR of X (better conditioned than the normal equations).
  const Eigen::Vector2d q_cf = X.householderQr().solve(y);
  fit.q1_closed_form = q_cf(0);
  fit.q2_closed_form = q_cf(1);

  // Ceres: one residual block per equation.
  double q[2] = {options.q1_initial, options.q2_initial};
  ceres::Problem problem;
  for (Eigen::Index i = 0; i < m; ++i)
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Eq_ve_Residual, 1, 2>(
                                 new Eq_ve_Residual{y(i), X(i, 0), X(i, 1)}),
                             nullptr, q);
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = options.max_iterations;
  so.function_tolerance = 1e-16;
  so.gradient_tolerance = 1e-16;
  so.parameter_tolerance = 1e-14;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  fit.q1 = q[0];
  fit.q2 = q[1];
  fit.ceres_iterations = static_cast<int>(summary.iterations.size());
  fit.ceres_termination = ceres::TerminationTypeToString(summary.termination_type);
  if (!summary.IsSolutionUsable() || !std::isfinite(q[0]) || !std::isfinite(q[1]))
    fail("v_e", "Ceres found no usable solution: " + summary.message);

  // Residual statistics at the Ceres solution, computed in the units of X (no overflow in
  // the squares) and given back in the caller's (ldexp: exact, a power of two); q1, q2, their
  // standard errors and correlation, R^2 and the DC gain have no unit.
  const Eigen::VectorXd res = y - X * Eigen::Vector2d(q[0], q[1]);
  const double ssr = res.squaredNorm();
  fit.residuals.resize(static_cast<std::size_t>(m));
  for (Eigen::Index i = 0; i < m; ++i)
    fit.residuals[static_cast<std::size_t>(i)] = std::ldexp(res(i), e);
  const double sigma = std::sqrt(ssr / static_cast<double>(m - 2));
  fit.residual_rms = std::ldexp(std::sqrt(ssr / static_cast<double>(m)), e);
  fit.residual_sigma = std::ldexp(sigma, e);
  fit.residual_mean = std::ldexp(res.mean(), e);
  fit.residual_max_abs = std::ldexp(res.cwiseAbs().maxCoeff(), e);
  double ssx = 0.0, ssy = 0.0;
  for (Eigen::Index i = 0; i < m; i += 2) {
    ssx += res(i) * res(i);
    ssy += res(i + 1) * res(i + 1);
  }
  fit.residual_rms_x = std::ldexp(std::sqrt(ssx / static_cast<double>(m / 2)), e);
  fit.residual_rms_y = std::ldexp(std::sqrt(ssy / static_cast<double>(m / 2)), e);
  const double sst = (y.array() - y.mean()).square().sum();
  fit.r_squared = sst > 0.0 ? 1.0 - ssr / sst : 0.0;
  const Eigen::Matrix2d cov = (X.transpose() * X).inverse() * (sigma * sigma);
  fit.q1_std = std::sqrt(cov(0, 0));
  fit.q2_std = std::sqrt(cov(1, 1));
  const double den = fit.q1_std * fit.q2_std;
  fit.q_correlation = den > 0.0 ? cov(0, 1) / den : 0.0;
  fit.dc_gain = fit.q2 / (1.0 - fit.q1);
  return fit;
}

}  // namespace swarmfly
