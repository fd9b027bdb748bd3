// Least-squares fit of the first-order velocity model eq:ve,
//     v_e(k+1) = q1 v_e(k) + q2 v_d(k+1),
// from one or many recorded series of (v_e, v_d) samples: the overdetermined system the
// paper writes after eq:ve, one equation per sample k >= 2 of every series and per axis
// (both axes share q1, q2). Solved with Ceres (AutoDiffCostFunction residuals) and
// cross-checked against the closed-form (Householder QR) least-squares solution.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <string>
#include <vector>

namespace swarmfly {

/// One recorded series: row k is sample k, columns are the x and y axes.
using VelocitySeries = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

struct FirstOrderFitOptions {
  /// Fewest equations (rows of the stacked system, both axes counted) accepted; the
  /// default 3 is the least that leaves one degree of freedom for the residual variance.
  int min_equations = 3;
  /// The stacked design matrix [v_e(k), v_d(k+1)] must have a reciprocal condition number
  /// (smallest over largest singular value, after scaling each column to unit norm) above
  /// this; otherwise q1 and q2 are not separately identifiable and the fit throws.
  double min_reciprocal_condition = 1e-8;
  /// Ceres iteration limit (the problem is linear: it converges in one or two steps).
  int max_iterations = 50;
  /// Starting point of the Ceres solve. Deliberately not the closed-form answer, so that
  /// the cross-check means something.
  double q1_initial = 0.0;
  double q2_initial = 0.0;

  /// Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

struct FirstOrderFit {
  double q1 = 0.0;  ///< Ceres estimate
  double q2 = 0.0;
  double q1_closed_form = 0.0;  ///< Householder QR least squares on the same system
  double q2_closed_form = 0.0;
  double q1_std = 0.0;  ///< standard errors: sqrt(diag(sigma^2 (X^T X)^-1))
  double q2_std = 0.0;
  double q_correlation = 0.0;  ///< correlation of the q1 and q2 estimates
  int n_equations = 0;         ///< rows of the stacked system (both axes)
  int n_series = 0;
  double residual_rms = 0.0;      ///< sqrt(SSR / n_equations) [m/s]
  double residual_sigma = 0.0;    ///< sqrt(SSR / (n_equations - 2)), unbiased [m/s]
  double residual_mean = 0.0;     ///< [m/s]
  double residual_max_abs = 0.0;  ///< [m/s]
  double residual_rms_x = 0.0;    ///< per-axis RMS [m/s]
  double residual_rms_y = 0.0;
  double r_squared = 0.0;             ///< 1 - SSR / sum (v_e(k+1) - mean)^2
  double reciprocal_condition = 0.0;  ///< of the column-scaled design matrix
  double dc_gain = 0.0;               ///< q2 / (1 - q1): steady-state v_e / v_d
  int ceres_iterations = 0;
  std::string ceres_termination;  ///< Ceres' termination type, e.g. "CONVERGENCE"
  std::vector<double> residuals;  ///< stacked residuals, series by series, x then y per sample
};

/// Fit q1, q2 of eq:ve. v_e[j] and v_d[j] are series j (same number of rows, >= 2 each).
/// Throws std::invalid_argument for: a different number of v_e and v_d series, mismatched
/// rows, a series shorter than 2 samples, a non-finite value (named by series, sample and
/// axis), fewer than min_equations equations, a constant input v_d over all equations, and a
/// design matrix too ill-conditioned to identify q1 and q2 separately.
FirstOrderFit fit_first_order(const std::vector<VelocitySeries>& v_e,
                              const std::vector<VelocitySeries>& v_d,
                              const FirstOrderFitOptions& options = {});

}  // namespace swarmfly
