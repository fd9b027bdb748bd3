// NEES/NIS-consistent tuning of a Kalman filter's diagonal Q and R with Ceres (sec. II-A:
// "Values of Q and R were set using the NEES metric ... to ensure consistency").
//
// The tuner is generic over a small "filter model" policy (transition + input + which
// measurement kinds exist). Two policies are provided: NeighbourModel (eq:model .. eq:pred,
// the bank of kalman.hpp) and FocalModel (eq:focal_model: e_d = exp(-dt/tau) on the velocity
// diagonal, B = (1 - e_d) on the velocity rows, input v_d). The filter runs inside the
// Ceres cost on ceres::Jet through the templated predict/innovation/correct of kalman.hpp.
//
// Data: Monte Carlo runs stored back to back (structure of arrays). Row i of a run is one
// step: predict to t[i] (with input u[i] for the focal model), then, unless kind[i] is
// None, correct with the 2-D measurement z[i] of the rows given by kind[i]. NEES is
// evaluated after every row (truth[i] is the true state at t[i]), NIS at every update.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "swarmfly/kalman.hpp"

namespace swarmfly {

/// Measurement kind of one row of a tuning log.
enum class TuningKind : std::int8_t {
  None = -1,         ///< no measurement: predict only (an evaluation step)
  Position = 0,      ///< h_p = 1 (UVDAR relative position; MRSE self position)
  Velocity = 1,      ///< h_v = 1 (neighbour model only)
  Acceleration = 2,  ///< h_a = 1 of the focal H^f (focal model only)
};

/// How the measurement covariance of a row is formed from the parameters of its kind.
enum class RModel : std::int8_t {
  Diagonal = 0,  ///< R = diag(r_x, r_y): the row's claimed R is ignored
  Scaled = 1,    ///< R = D R_claimed D, D = diag(sqrt(r_x), sqrt(r_y)): r are variance scales
};

enum class TuningMode : std::int8_t {
  Nees = 0,  ///< truth available: match NEES (plus NIS and whiteness terms, see tuning.md)
  Nis = 1,   ///< no truth: match NIS and innovation whiteness only
};

/// Transition of the neighbour model (eq:model_info), no input.
struct NeighbourModel {
  static constexpr bool has_input = false;
  static bool allows(TuningKind k) {
    return k == TuningKind::None || k == TuningKind::Position || k == TuningKind::Velocity;
  }
  template <typename T, typename Tq>
  void predict(Vec6T<T>& x, Mat6T<T>& P, const Vec6T<Tq>& q, double dt, const Vec2& /*u*/) const {
    swarmfly::predict(x, P, q, dt);
  }
};

/// Prediction of the focal model (eq:focal_model and its prediction step):
/// x <- A_f x + B u, P <- A_f P A_f^T + diag(q) dt, with e_d = exp(-dt / tau) on the
/// velocity diagonal of A_f and B = (1 - e_d) on the velocity rows.
/// velocity_from_acceleration: A_f[2,4] = A_f[3,5] = dt (the paper's A), or 0 (the
/// consistent discretisation), as EnhancedMrseParams::velocity_from_acceleration and
/// focal_transition.
template <typename T, typename Tq>
void focal_predict(Vec6T<T>& x, Mat6T<T>& P, const Vec6T<Tq>& q, double dt, const Vec2& u,
                   double tau, bool velocity_from_acceleration = true) {
  const double ed = std::exp(-dt / tau);
  // Rows of A_f M without forming A_f (A_f is the neighbour A with e_d on the velocity
  // diagonal); row order matters: positions use the old velocities.
  auto rows = [&](auto& m) {
    const T h(dt), h2(0.5 * dt * dt), e(ed);
    for (int c = 0; c < m.cols(); ++c) {
      m(0, c) += h * m(2, c) + h2 * m(4, c);
      m(1, c) += h * m(3, c) + h2 * m(5, c);
      if (velocity_from_acceleration) {
        m(2, c) = e * m(2, c) + h * m(4, c);
        m(3, c) = e * m(3, c) + h * m(5, c);
      } else {
        m(2, c) = e * m(2, c);
        m(3, c) = e * m(3, c);
      }
    }
  };
  rows(x);
  x(2) += T((1.0 - ed) * u(0));
  x(3) += T((1.0 - ed) * u(1));
  rows(P);  // A P
  Mat6T<T> Pt = P.transpose();
  rows(Pt);  // A (A P)^T = A P A^T as P is symmetric
  P = Pt;
  for (int i = 0; i < 6; ++i) P(i, i) += T(q(i)) * T(dt);
}

/// The focal MRSE filter's model; tau is the velocity time constant [s].
struct FocalModel {
  static constexpr bool has_input = true;
  double tau = 0.5;
  bool velocity_from_acceleration = true;  ///< see focal_predict
  static bool allows(TuningKind k) {
    return k == TuningKind::None || k == TuningKind::Position || k == TuningKind::Acceleration;
  }
  template <typename T, typename Tq>
  void predict(Vec6T<T>& x, Mat6T<T>& P, const Vec6T<Tq>& q, double dt, const Vec2& u) const {
    focal_predict(x, P, q, dt, u, tau, velocity_from_acceleration);
  }
};

/// Monte Carlo runs back to back. n rows; run r is rows [run_offsets[r], run_offsets[r+1]).
struct TuningData {
  std::vector<std::size_t> run_offsets;  ///< runs + 1 entries, starting at 0
  std::vector<double> t;                 ///< n stamps [s], non-decreasing inside a run
  std::vector<std::int8_t> kind;         ///< n, TuningKind
  std::vector<double> z;                 ///< n x 2 (ignored for kind None)
  std::vector<double> R;                 ///< n x 2 x 2 claimed covariance (ignored for None)
  std::vector<double> u;                 ///< n x 2 input (focal model), or empty
  std::vector<double> truth;             ///< n x 6 true states, or empty (NIS mode)
  std::vector<double> x0;                ///< runs x 6 initial states, or empty (see below)

  std::size_t runs() const { return run_offsets.empty() ? 0 : run_offsets.size() - 1; }
  std::size_t rows() const { return t.size(); }
  bool has_truth() const { return !truth.empty(); }
  /// Throws std::invalid_argument naming the field and, where it helps, the run and row.
  /// Without x0 the first row of every run must be a position measurement: the track is
  /// created from it as the neighbour bank does.
  void validate(bool needs_truth, bool needs_input) const;
};

/// Noise parameters (the quantities tuned) plus the fixed initial covariance.
struct NoiseParams {
  /// Diagonal of Q as a rate for [x, y, vx, vy, ax, ay]; predict adds diag(q) dt.
  Vec6 process_noise = (Vec6() << 0.01, 0.01, 0.1, 0.1, 2.0, 2.0).finished();
  /// Row k = TuningKind k (position, velocity, acceleration): (r_x, r_y), variances in
  /// RModel::Diagonal, variance scales in RModel::Scaled.
  Eigen::Matrix<double, 3, 2, Eigen::RowMajor> measurement_noise =
      Eigen::Matrix<double, 3, 2, Eigen::RowMajor>::Ones();
  /// Diagonal of P at the start of a run (position entries replaced by the first R when
  /// the run has no x0). Not tuned.
  Vec6 initial_covariance = (Vec6() << 1.0, 1.0, 9.0, 9.0, 4.0, 4.0).finished();
  void validate() const;
};

/// Options of the tuner (Ceres and objective). Defaults are documented in tuning.md.
struct TuningOptions {
  TuningMode mode = TuningMode::Nees;
  RModel r_model = RModel::Diagonal;
  /// Residual of each chi-square statistic: "deviance" (matches the arithmetic mean, the
  /// average-NEES criterion) or "log_ratio" (matches the mean log; less tail-sensitive).
  std::string statistic = "deviance";
  int burn_in = 10;               ///< first rows of every run left out of the objective
  int nis_window = 4;             ///< per-axis NIS summed over this many updates
  int whiteness_lags = 10;        ///< innovation autocorrelation lags in the objective
  double nees_weight = 1.0;       ///< weight of the per-step NEES residuals
  double nis_weight = 1.0;        ///< weight of the windowed NIS residuals
  double whiteness_weight = 1.0;  ///< weight of the autocorrelation residuals
  std::string loss = "none";      ///< robust loss per run: none, huber, cauchy, soft_l1
  double loss_scale = 2.0;        ///< its scale, on a run's RMS standardized residual
  bool tune_q[6] = {true, true, true, true, true, true};
  bool tune_r[3][2] = {{true, true}, {true, true}, {true, true}};
  double log_lower = -25.0;  ///< bounds on every log-variance (positive by construction)
  double log_upper = 15.0;
  int max_iterations = 100;
  double function_tolerance = 1e-6;
  double gradient_tolerance = 1e-8;
  double parameter_tolerance = 1e-6;
  int num_threads = 1;
  double probability = 0.95;  ///< of the two-sided chi-square interval of the result
  /// Mahalanobis gate as in NeighbourFilterParams (chi-square(2) probability); 0: no gate.
  /// A gated update is not applied, and contributes its expectation to the NIS and
  /// whiteness residuals (so the residual count does not depend on the parameters).
  double gate_probability = 0.0;
  /// Seconds without an applied position after which the next position row re-creates
  /// the track (NeighbourFilterParams::timeout); infinity: never. A re-created row
  /// contributes its expectation like a gated one.
  double timeout = std::numeric_limits<double>::infinity();
  void validate() const;
};

/// Average NEES and NIS over runs at every step index, with the chi-square interval.
struct ConsistencyStats {
  std::vector<double> nees;     ///< per step: mean over runs of the full-state NEES (NaN: none)
  std::vector<int> nees_count;  ///< runs contributing at that step
  std::vector<double> nees_lo, nees_hi;  ///< chi2(6 N)/N quantiles (1-p)/2, (1+p)/2
  std::vector<double> nis;               ///< per step: mean 2-D NIS over runs with an update
  std::vector<int> nis_count;
  std::vector<double> nis_lo, nis_hi;
  double nees_fraction_inside = NAN;  ///< over steps >= burn_in with a value
  double nis_fraction_inside = NAN;
  double nees_mean = NAN;  ///< over all rows >= burn_in (expectation 6)
  double nis_mean = NAN;   ///< over all applied updates >= burn_in (expectation 2)
  long gated = 0;          ///< updates rejected by the gate (all rows)
  long recreated = 0;      ///< tracks re-created after the timeout
};

struct TuningResult {
  NoiseParams initial, tuned;
  ConsistencyStats before, after;
  // Ceres summary as plain fields.
  bool converged = false;   ///< Ceres reported CONVERGENCE
  bool usable = false;      ///< the solution is usable (CONVERGENCE or NO_CONVERGENCE)
  std::string termination;  ///< CONVERGENCE, NO_CONVERGENCE, FAILURE, USER_SUCCESS, ...
  std::string message;
  double initial_cost = NAN, final_cost = NAN;
  int iterations = 0, successful_steps = 0, unsuccessful_steps = 0;
  int num_residuals = 0, num_parameters = 0, num_threads_used = 0;
  double time_s = NAN;
  std::string brief_report;
};

/// Two-sided quantile of the chi-square distribution with `dof` degrees of freedom.
double chi2_quantile(double p, double dof);
/// E[log X] and Var[log X] for X ~ chi2(dof) (digamma and trigamma of dof/2).
double log_chi2_mean(double dof);
double log_chi2_var(double dof);

/// Runs the filter with double parameters and returns the consistency statistics.
/// gate_probability: as TuningOptions::gate_probability (0: no gate).
ConsistencyStats evaluate_neighbour(const TuningData& d, const NoiseParams& p, RModel r_model,
                                    int burn_in, double probability, double gate_probability = 0.0,
                                    double timeout = std::numeric_limits<double>::infinity());
/// velocity_from_acceleration: see focal_predict.
ConsistencyStats evaluate_focal(const TuningData& d, const NoiseParams& p, double tau,
                                RModel r_model, int burn_in, double probability,
                                double gate_probability = 0.0,
                                double timeout = std::numeric_limits<double>::infinity(),
                                bool velocity_from_acceleration = true);

/// The solve (call without the Python GIL).
TuningResult tune_neighbour(const TuningData& d, const NoiseParams& initial,
                            const TuningOptions& options);
TuningResult tune_focal(const TuningData& d, const NoiseParams& initial, double tau,
                        const TuningOptions& options, bool velocity_from_acceleration = true);

// ---------------------------------------------------------------------------------------
// The filter run shared by the cost (T = ceres::Jet) and the evaluation (T = double).

namespace tuning_detail {

/// Measurement covariance of a row from log-parameters lr = (log r_x, log r_y).
template <typename T>
Mat2T<T> measurement_cov(RModel m, const T* lr, const double* Rc) {
  using std::exp;
  Mat2T<T> R;
  if (m == RModel::Diagonal) {
    R << exp(lr[0]), T(0.0), T(0.0), exp(lr[1]);
  } else {
    const T dx = exp(T(0.5) * lr[0]), dy = exp(T(0.5) * lr[1]);
    R << dx * dx * Rc[0], dx * dy * Rc[1], dx * dy * Rc[2], dy * dy * Rc[3];
  }
  return R;
}

/// What the filter reports after one row.
template <typename T>
struct StepView {
  std::size_t row;  ///< global row index
  std::size_t k;    ///< step index inside the run
  const Vec6T<T>& x;
  const Mat6T<T>& P;
  const Innovation<T>* inn;  ///< nullptr for kind None
  TuningKind kind;
  bool gated;    ///< the innovation exceeded the gate: not applied (x, P are the prediction)
  bool created;  ///< the track was (re-)created from this position row (no innovation)
};

/// Runs the filter over run r. theta = [log q (6), log r (3 x 2)].
/// gate: NIS threshold above which a measurement is rejected as by the neighbour bank's
/// Mahalanobis gate (<= 0: no gate). timeout: as NeighbourFilterParams::timeout, a
/// position row more than `timeout` seconds after the last applied position re-creates
/// the track from itself (the bank drops the track and creates a new one).
template <typename T, typename Model, typename F>
void run_filter(const Model& model, const TuningData& d, std::size_t r, const T* theta,
                const Vec6& initial_covariance, RModel r_model, F&& on_step, double gate = 0.0,
                double timeout = std::numeric_limits<double>::infinity()) {
  using std::exp;
  Vec6T<T> q;
  for (int i = 0; i < 6; ++i) q(i) = exp(theta[i]);
  const std::size_t b = d.run_offsets[r], e = d.run_offsets[r + 1];
  Vec6T<T> x = Vec6T<T>::Zero();
  Mat6T<T> P = Mat6T<T>::Zero();
  for (int i = 0; i < 6; ++i) P(i, i) = T(initial_covariance(i));
  const bool from_x0 = !d.x0.empty();
  if (from_x0)
    for (int i = 0; i < 6; ++i) x(i) = T(d.x0[6 * r + i]);
  double t_prev = d.t[b];
  double t_pos = d.t[b];  // last applied (or creating) position row
  const Vec2 zero_u = Vec2::Zero();
  for (std::size_t i = b; i < e; ++i) {
    const auto kind = static_cast<TuningKind>(d.kind[i]);
    const Vec2 u = d.u.empty() ? zero_u : Vec2(d.u[2 * i], d.u[2 * i + 1]);
    const double dt = d.t[i] - t_prev;
    t_prev = d.t[i];
    const bool stale = kind == TuningKind::Position && d.t[i] - t_pos > timeout;
    if ((i == b && !from_x0) || stale) {
      // Track creation as in the neighbour bank: position from the measurement, its R as
      // the position covariance, velocity and acceleration zero.
      const Mat2T<T> R0 = measurement_cov<T>(r_model, theta + 6, &d.R[4 * i]);
      x.setZero();
      P.setZero();
      for (int j = 0; j < 6; ++j) P(j, j) = T(initial_covariance(j));
      x(0) = T(d.z[2 * i]);
      x(1) = T(d.z[2 * i + 1]);
      P.template block<2, 2>(0, 0) = R0;
      t_pos = d.t[i];
      on_step(StepView<T>{i, i - b, x, P, nullptr, kind, false, true});
      continue;
    }
    if (dt > 0.0) model.predict(x, P, q, dt, u);
    if (kind == TuningKind::None) {
      on_step(StepView<T>{i, i - b, x, P, nullptr, kind, false, false});
      continue;
    }
    const int kk = static_cast<int>(kind);
    const Observed rows = kind == TuningKind::Position   ? Observed::Position
                          : kind == TuningKind::Velocity ? Observed::Velocity
                                                         : Observed::Acceleration;
    const Mat2T<T> R = measurement_cov<T>(r_model, theta + 6 + 2 * kk, &d.R[4 * i]);
    const Vec2 z(d.z[2 * i], d.z[2 * i + 1]);
    const Innovation<T> in = innovation(x, P, rows, z, R);
    const bool gated = gate > 0.0 && in.nis > T(gate);
    if (!gated) correct(x, P, rows, in);
    if (!gated && kind == TuningKind::Position) t_pos = d.t[i];
    on_step(StepView<T>{i, i - b, x, P, &in, kind, gated, false});
  }
}

/// v^T M^-1 v for a small symmetric positive definite M (Cholesky, works with Jets).
template <typename T, int N>
T quad_inv(const Eigen::Matrix<T, N, N>& M, const Eigen::Matrix<T, N, 1>& v) {
  using std::sqrt;
  Eigen::Matrix<T, N, N> L = Eigen::Matrix<T, N, N>::Zero();
  for (int j = 0; j < N; ++j) {
    T s = M(j, j);
    for (int k = 0; k < j; ++k) s -= L(j, k) * L(j, k);
    L(j, j) = sqrt(s);
    for (int i = j + 1; i < N; ++i) {
      T a = M(i, j);
      for (int k = 0; k < j; ++k) a -= L(i, k) * L(j, k);
      L(i, j) = a / L(j, j);
    }
  }
  // Forward substitution L w = v; result is |w|^2.
  Eigen::Matrix<T, N, 1> w;
  T out(0.0);
  for (int i = 0; i < N; ++i) {
    T a = v(i);
    for (int k = 0; k < i; ++k) a -= L(i, k) * w(k);
    w(i) = a / L(i, i);
    out += w(i) * w(i);
  }
  return out;
}

/// NEES of the 3 states [p, v, a] of one axis (0 = x, 1 = y) against the truth.
template <typename T>
T axis_nees(const Vec6T<T>& x, const Mat6T<T>& P, const double* truth, int axis) {
  const int idx[3] = {axis, axis + 2, axis + 4};
  Eigen::Matrix<T, 3, 3> M;
  Eigen::Matrix<T, 3, 1> e;
  for (int i = 0; i < 3; ++i) {
    e(i) = x(idx[i]) - T(truth[idx[i]]);
    for (int j = 0; j < 3; ++j) M(i, j) = P(idx[i], idx[j]);
  }
  return quad_inv<T, 3>(M, e);
}

}  // namespace tuning_detail

}  // namespace swarmfly
