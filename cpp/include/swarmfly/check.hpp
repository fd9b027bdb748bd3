// Input checks shared by the whole core. Every failure throws std::invalid_argument whose
// message starts with the field's name, so that a caller (or the Python bindings, which
// turn it into ValueError) can tell the user exactly what was wrong.
#pragma once

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>

namespace swarmfly {

[[noreturn]] inline void fail(const std::string& field, const std::string& what) {
  throw std::invalid_argument(field + ": " + what);
}

inline std::string fmt(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

inline void check_finite(const char* field, double v) {
  if (!std::isfinite(v)) fail(field, "must be finite, got " + fmt(v));
}

inline void check_positive(const char* field, double v) {
  if (!(v > 0.0) || !std::isfinite(v)) fail(field, "must be finite and > 0, got " + fmt(v));
}

inline void check_nonnegative(const char* field, double v) {
  if (!(v >= 0.0) || !std::isfinite(v)) fail(field, "must be finite and >= 0, got " + fmt(v));
}

inline void check_range(const char* field, double v, double lo, double hi) {
  if (!(v >= lo && v <= hi))
    fail(field, "must lie in [" + fmt(lo) + ", " + fmt(hi) + "], got " + fmt(v));
}

template <typename Derived>
void check_finite(const char* field, const Eigen::MatrixBase<Derived>& m) {
  if (!m.allFinite()) fail(field, "must be finite (contains NaN or inf)");
}

/// Largest magnitude of a position, velocity or acceleration input: beyond it the squared
/// norm of a 2-D vector overflows a double and the geometry built on it silently breaks (a
/// goal 1e155 m away gave the control law a zero goal term). 1e150 m (or m/s) is beyond any
/// physical scene, so the bound only refuses what the arithmetic cannot carry.
constexpr double kMaxMagnitude = 1e150;

/// Finite and at most kMaxMagnitude in magnitude (false for NaN): the same cost as isfinite.
inline bool within_magnitude(double v) {
  return std::abs(v) <= kMaxMagnitude;
}

inline std::string magnitude_message() {
  return "must be finite and at most 1e150 in magnitude (a squared norm overflows beyond)";
}

inline void check_magnitude(const char* field, double v) {
  if (!within_magnitude(v)) fail(field, magnitude_message() + ", got " + fmt(v));
}

template <typename Derived>
void check_magnitude(const char* field, const Eigen::MatrixBase<Derived>& m) {
  for (Eigen::Index i = 0; i < m.size(); ++i)
    if (!within_magnitude(m.derived().data()[i]))
      fail(field, magnitude_message() + ", got " + fmt(m.derived().data()[i]));
}

template <typename Derived>
void check_positive(const char* field, const Eigen::MatrixBase<Derived>& m) {
  for (Eigen::Index i = 0; i < m.size(); ++i) {
    const double v = m.derived().data()[i];
    if (!(v > 0.0) || !std::isfinite(v))
      fail(field, "entries must be finite and > 0, entry " + std::to_string(i) + " is " + fmt(v));
  }
}

template <typename Derived>
void check_nonnegative(const char* field, const Eigen::MatrixBase<Derived>& m) {
  for (Eigen::Index i = 0; i < m.size(); ++i) {
    const double v = m.derived().data()[i];
    if (!(v >= 0.0) || !std::isfinite(v))
      fail(field, "entries must be finite and >= 0, entry " + std::to_string(i) + " is " + fmt(v));
  }
}

/// Largest entry of a filter's noise or initial-covariance diagonal (a variance or a
/// variance rate). With stamps up to kMaxTime a prediction grows a position variance by
/// about q dt^5 / 20 <= 1e80, so the 2x2 innovation determinant stays far below the double
/// range; above it (1e160 was accepted) the determinant overflowed to inf and every update
/// was "applied" with a zero gain.
constexpr double kMaxVariance = 1e30;
/// Largest magnitude of a time stamp [s] of the filters and the stack (317 years: Unix time
/// in seconds fits). Beyond it one prediction's dt^5 overflows the variances.
constexpr double kMaxTime = 1e10;
/// Relative tolerance of a bound on the difference of two stamps (max_velocity_lag,
/// max_gap): of the bound and of the later stamp, for stamps built by adding periods.
constexpr double kStampTolerance = 1e-9;
/// The largest difference of stamps that `bound` admits next to the stamp `t`.
inline double stamp_bound(double bound, double t) {
  return bound + kStampTolerance * (bound + std::abs(t));
}

/// Largest standard deviation a parameter may claim: its square is at most kMaxVariance.
constexpr double kMaxSigma = 1e15;

/// v <= hi, hi written as `limit` in the message (fmt would print 1e150 as 17 digits).
inline void check_at_most(const char* field, double v, double hi, const char* limit,
                          const char* why) {
  if (!(v <= hi)) fail(field, std::string("must be <= ") + limit + " (" + why + "), got " + fmt(v));
}

/// v <= hi, in the Python dataclasses' words ("must be <= 10, got 11").
inline void check_at_most_plain(const char* field, double v, double hi) {
  if (!(v <= hi)) fail(field, "must be <= " + fmt(hi) + ", got " + fmt(v));
}

/// A claimed standard deviation: its square is a filter variance, at most kMaxVariance.
inline void check_sigma(const char* field, double v) {
  check_at_most(field, v, kMaxSigma, "1e15", "its square is a variance, <= 1e30");
}

/// A period or interval [s] a filter predicts over: at most kMaxTime.
inline void check_period(const char* field, double v) {
  check_at_most(field, v, kMaxTime, "1e10 s", "the filters' time bound");
}

inline void check_time_stamp(const char* field, double t) {
  if (!(std::abs(t) <= kMaxTime))
    fail(field,
         "must be finite and at most 1e10 s in magnitude (a prediction over a longer "
         "interval overflows the covariance), got " +
             fmt(t));
}

/// Entries finite, >= 0 (> 0 with positive) and at most kMaxVariance.
template <typename Derived>
void check_variances(const char* field, const Eigen::MatrixBase<Derived>& m, bool positive) {
  positive ? check_positive(field, m) : check_nonnegative(field, m);
  for (Eigen::Index i = 0; i < m.size(); ++i)
    if (!(m.derived().data()[i] <= kMaxVariance))
      fail(field,
           "entries must be at most 1e30 (a prediction's variance would overflow its "
           "innovation's determinant), entry " +
               std::to_string(i) + " is " + fmt(m.derived().data()[i]));
}

/// Determinant of the less definite of the two symmetric matrices that the triangles of
/// [[a, b], [c, d]] give, a d - max(b^2, c^2): a covariance within the symmetry tolerance
/// passes the definiteness test whichever triangle a filter keeps (the full determinant
/// a d - b c had passed [[1, 1 - 5e-10], [1 + 4e-10, 1]], whose kept triangle is
/// indefinite). For b == c it is the determinant itself, bit for bit.
inline double det2_kept(double a, double b, double c, double d) {
  return a * d - std::max(b * b, c * c);
}

/// Why a 2x2 covariance that may be singular (an exactly known position) is not one, or
/// nullptr: finite, symmetric to 1e-9 of its own largest entry, a non-negative diagonal and
/// det2_kept >= -1e-12 max|P|^2. The one rule of the law's, the MRSE's and Algorithm 1's
/// position-covariance checks (check_psd2, check_obs, VelocityEstimator::check_inputs).
inline const char* psd2_fault(const Eigen::Matrix2d& P) {
  if (!P.allFinite()) return "must be finite (contains NaN or inf)";
  const double scale = P.cwiseAbs().maxCoeff();
  if (std::abs(P(0, 1) - P(1, 0)) > 1e-9 * scale) return "must be symmetric";
  const double det = det2_kept(P(0, 0), P(0, 1), P(1, 0), P(1, 1));
  if (P(0, 0) < 0.0 || P(1, 1) < 0.0 || det < -1e-12 * scale * scale)
    return "must be positive semi-definite";
  return nullptr;
}

inline void check_psd2(const char* field, const Eigen::Matrix2d& P) {
  if (const char* why = psd2_fault(P)) fail(field, why);
}

/// A Mahalanobis gate's probability, as every filter takes it: in (0, 1], or none. 1 is no
/// gate, as none is: its chi-square quantile is inf, so every update passes (it is how a
/// scenario file, TOML without a null, writes "off").
inline void check_gate_probability(const std::optional<double>& gate_probability) {
  if (!gate_probability) return;
  const double p = *gate_probability;
  if (!(p > 0.0 && p <= 1.0))
    fail("gate_probability", "must lie in (0, 1], or be None (1 and None: no gate), got " + fmt(p));
}

/// A 2x2 covariance must be finite, at most kMaxMagnitude in magnitude (beyond, its
/// determinant overflows to inf and "passes" the positive-definite test: a UVDAR R of 1e160
/// had flown the stack to NaN), symmetric (to a relative 1e-9) and positive definite.
inline void check_covariance2(const char* field, const Eigen::Matrix2d& R) {
  if (!R.allFinite()) fail(field, "must be finite (contains NaN or inf)");
  for (Eigen::Index i = 0; i < 4; ++i)
    if (!within_magnitude(R.data()[i]))
      fail(field, "must be at most 1e150 in magnitude (its determinant overflows beyond), got " +
                      fmt(R.data()[i]));
  // Relative to the matrix's own size: with a floor at 1, R = [[1e-10, 4e-10], [-4e-10,
  // 1e-10]] had passed, and the triangle the filters keep made it indefinite.
  const double scale = R.cwiseAbs().maxCoeff();
  if (std::abs(R(0, 1) - R(1, 0)) > 1e-9 * scale)
    fail(field, "must be symmetric, got off-diagonal " + fmt(R(0, 1)) + " and " + fmt(R(1, 0)));
  // A normal determinant (>= DBL_MIN, 2.2e-308): a subnormal one (R = 1e-155 I) passed
  // "> 0" and then inverted to inf, a NaN fix reported as a result.
  const double det = det2_kept(R(0, 0), R(0, 1), R(1, 0), R(1, 1));
  if (!(R(0, 0) > 0.0) || !(det >= std::numeric_limits<double>::min()))
    fail(field, "must be positive definite, got diagonal (" + fmt(R(0, 0)) + ", " + fmt(R(1, 1)) +
                    ") and determinant " + fmt(det));
}

/// A covariance a caller gives as a filter's initial state (e.g. the MRSE's P0): finite,
/// symmetric to a relative 1e-9 (as check_covariance2) and positive semi-definite: its
/// smallest eigenvalue (of the symmetric part) >= -1e-12 max|P|, a margin far above the
/// eigensolver's rounding (~1e-16 max|P|). Singular matrices (an exactly known state) pass.
template <int N>
void check_covariance_psd(const char* field, const Eigen::Matrix<double, N, N>& P) {
  if (!P.allFinite()) fail(field, "must be finite (contains NaN or inf)");
  const double amax = P.cwiseAbs().maxCoeff();
  const double scale = amax;  // relative, as check_covariance2
  for (Eigen::Index i = 0; i < P.rows(); ++i)
    for (Eigen::Index j = i + 1; j < P.cols(); ++j)
      if (std::abs(P(i, j) - P(j, i)) > 1e-9 * scale)
        fail(field, "must be symmetric positive semi-definite, got entries (" + std::to_string(i) +
                        ", " + std::to_string(j) + ") = " + fmt(P(i, j)) + " and (" +
                        std::to_string(j) + ", " + std::to_string(i) + ") = " + fmt(P(j, i)));
  const Eigen::Matrix<double, N, N> S = 0.5 * (P + P.transpose());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>> eig(S, Eigen::EigenvaluesOnly);
  const double lmin = eig.eigenvalues().minCoeff();
  if (!(lmin >= -1e-12 * amax))
    fail(field, "must be symmetric positive semi-definite, got smallest eigenvalue " + fmt(lmin));
}

}  // namespace swarmfly
