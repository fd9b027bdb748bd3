// Kalman filter primitives of the paper's neighbour model (eq:model .. eq:pred).
//
// State layout everywhere: [x, y, vx, vy, ax, ay] (SI units, frame L of the focal UAV).
// The functions are templates on the scalar so that the same code runs with double in
// the filter bank and with ceres::Jet inside the Q/R tuner's cost (one filter, not two).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <optional>

// predict and correct are inlined into their callers (a handful each: the bank's update and
// prediction, the MRSE's update, the tuner): GCC leaves these ~160-instruction bodies out of
// line, and the call then costs the argument set-up and, for correct, the innovation spilled
// to memory and read back. Inlining changes no result (the same operations on the same
// operands; no contraction without -march).
#if defined(__GNUC__)
#define SWARMFLY_KALMAN_INLINE inline __attribute__((always_inline))
#else
#define SWARMFLY_KALMAN_INLINE inline
#endif

namespace swarmfly {

template <typename T>
using Vec2T = Eigen::Matrix<T, 2, 1>;
template <typename T>
using Mat2T = Eigen::Matrix<T, 2, 2>;
template <typename T>
using Vec6T = Eigen::Matrix<T, 6, 1>;
template <typename T>
using Mat6T = Eigen::Matrix<T, 6, 6>;
template <typename T>
using Mat62T = Eigen::Matrix<T, 6, 2>;

using Vec2 = Vec2T<double>;
using Mat2 = Mat2T<double>;
using Vec6 = Vec6T<double>;
using Mat6 = Mat6T<double>;

/// Which rows of the state a 2-D measurement observes (eq:meas_matrix: h_p or h_v; the
/// focal model's H^f adds h_a). The value is the index of the first observed state.
enum class Observed : int { Position = 0, Velocity = 2, Acceleration = 4 };

/// Transition matrix A(dt) of eq:model_info (constant acceleration per axis).
template <typename T = double>
Mat6T<T> transition(double dt) {
  Mat6T<T> A = Mat6T<T>::Identity();
  const T h(dt), h2(0.5 * dt * dt);
  A(0, 2) = h;
  A(1, 3) = h;
  A(0, 4) = h2;
  A(1, 5) = h2;
  A(2, 4) = h;
  A(3, 5) = h;
  return A;
}

namespace detail {
// Rows of A*M for the A of eq:model_info, without forming A (A is I + dt S + dt^2/2 S^2
// with S the shift by two states).
template <typename T, typename M>
void apply_transition_rows(M& m, double dt) {
  const T h(dt), h2(0.5 * dt * dt);
  for (int c = 0; c < m.cols(); ++c) {
    m(0, c) += h * m(2, c) + h2 * m(4, c);
    m(1, c) += h * m(3, c) + h2 * m(5, c);
    m(2, c) += h * m(4, c);
    m(3, c) += h * m(5, c);
  }
}

// Copy the strictly lower triangle onto the upper one: an exactly symmetric matrix.
template <typename T>
void mirror_lower(Mat6T<T>& P) {
  for (int c = 1; c < 6; ++c)
    for (int r = 0; r < c; ++r) P(r, c) = P(c, r);
}

// Rows 0, 1 (the position rows) of A P for the A of eq:model_info.
template <typename T>
Eigen::Matrix<T, 2, 6> position_rows_AP(const Mat6T<T>& P, const T& h, const T& h2) {
  return P.template middleRows<2>(0) +
         (h * P.template middleRows<2>(2) + h2 * P.template middleRows<2>(4));
}
}  // namespace detail

/// Prediction of eq:pred for a variable dt: x <- A x, P <- A P A^T + diag(q) dt.
/// q is a rate (per second): the noise added grows with the time predicted, not with the
/// number of calls. First order (a rectangle rule of continuous white noise): the covariance
/// depends on how an interval is split by O(dt), unless only position noise is set.
/// P is taken symmetric and returned exactly symmetric: the lower triangle of A P A^T is
/// mirrored onto the upper one (correct does the same, so a bank's P is always symmetric).
template <typename T, typename Tq>
SWARMFLY_KALMAN_INLINE void predict(Vec6T<T>& x, Mat6T<T>& P, const Vec6T<Tq>& q, double dt) {
  detail::apply_transition_rows<T>(x, dt);
  const T h(dt), h2(0.5 * dt * dt);
  // Q dt first, into a local: the compiler then need not assume q aliases P.
  T qdt[6];
  for (int i = 0; i < 6; ++i) qdt[i] = T(q(i)) * T(dt);
  // Column c of M = A P: the rows of A on column c of P (rows 0, 1 read the old rows 2, 3).
  auto rows_of_A = [&](int c) {
    Vec6T<T> m = P.col(c);
    m.template segment<2>(0) += h * m.template segment<2>(2) + h2 * m.template segment<2>(4);
    m.template segment<2>(2) += h * m.template segment<2>(4);
    return m;
  };
  // P = M A^T: column j of the result is M applied to row j of A. Columns j, j + 2, j + 4
  // of M make columns j, j + 2, j + 4 of the result, so M is formed three columns at a time
  // and never stored (each coefficient is the same expression as with M as a whole matrix).
  for (int j = 0; j < 2; ++j) {
    const Vec6T<T> m4 = rows_of_A(j + 4);
    const Vec6T<T> m2 = rows_of_A(j + 2);
    const Vec6T<T> m0 = rows_of_A(j);
    P.col(j + 4) = m4;
    P.col(j + 2) = m2 + h * m4;
    P.col(j) = m0 + (h * m2 + h2 * m4);
  }
  for (int i = 0; i < 6; ++i) P(i, i) += qdt[i];
  detail::mirror_lower(P);
}

/// The position block of the covariance predict() would give for a step dt >= 0, without
/// changing P: the prior of a position measurement dt past the state's stamp. Bit for bit
/// the position block of predict().
template <typename T, typename Tq>
Mat2T<T> predicted_position_covariance(const Mat6T<T>& P, const Vec6T<Tq>& q, double dt) {
  const T h(dt), h2(0.5 * dt * dt);
  const Eigen::Matrix<T, 2, 6> M0 = detail::position_rows_AP<T>(P, h, h2);
  Mat2T<T> C = M0.template leftCols<2>() +
               (h * M0.template middleCols<2>(2) + h2 * M0.template rightCols<2>());
  C(0, 0) += T(q(0)) * T(dt);
  C(1, 1) += T(q(1)) * T(dt);
  C(0, 1) = C(1, 0);
  return C;
}

/// Innovation of a 2-D measurement of the rows starting at `rows`.
template <typename T>
struct Innovation {
  Vec2T<T> nu;    ///< z - H x
  Mat2T<T> S;     ///< H P H^T + R
  Mat2T<T> Sinv;  ///< S^-1
  T nis;          ///< nu^T S^-1 nu (normalized innovation squared)
};

namespace detail {
// S^-1 (the 2x2 inverse by its determinant) and the NIS of an innovation whose nu and S are
// set: the one place innovation() and late_velocity_innovation() compute them.
template <typename T>
SWARMFLY_KALMAN_INLINE void finish_innovation(Innovation<T>& in) {
  const T det = in.S(0, 0) * in.S(1, 1) - in.S(0, 1) * in.S(1, 0);
  in.Sinv(0, 0) = in.S(1, 1) / det;
  in.Sinv(1, 1) = in.S(0, 0) / det;
  in.Sinv(0, 1) = -in.S(0, 1) / det;
  in.Sinv(1, 0) = -in.S(1, 0) / det;
  in.nis = in.nu.dot(in.Sinv * in.nu);
}

// The correction with a given P H^T (correct's and correct_late's).
template <typename T>
SWARMFLY_KALMAN_INLINE void correct_with(Vec6T<T>& x, Mat6T<T>& P, const Mat62T<T>& PHt,
                                         const Innovation<T>& in) {
  const Mat62T<T> K = PHt * in.Sinv;
  x += K * in.nu;
  P.noalias() -= K * PHt.transpose();
  mirror_lower(P);
}
}  // namespace detail

template <typename T, typename Tz, typename TR>
Innovation<T> innovation(const Vec6T<T>& x, const Mat6T<T>& P, Observed rows, const Vec2T<Tz>& z,
                         const Mat2T<TR>& R) {
  const int o = static_cast<int>(rows);
  Innovation<T> in;
  in.nu = z.template cast<T>() - x.template segment<2>(o);
  in.S = P.template block<2, 2>(o, o) + R.template cast<T>();
  detail::finish_innovation(in);
  return in;
}

/// Correction of eq:corr1 .. eq:corr3 with a given innovation. The covariance update is
/// written P - K S K^T, which equals eq:corr3 (and the Joseph form) for the optimal gain
/// and is symmetric in exact arithmetic; its lower triangle is mirrored onto the upper one,
/// so P stays exactly symmetric (predict relies on it).
template <typename T>
SWARMFLY_KALMAN_INLINE void correct(Vec6T<T>& x, Mat6T<T>& P, Observed rows,
                                    const Innovation<T>& in) {
  const int o = static_cast<int>(rows);
  const Mat62T<T> PHt = P.template middleCols<2>(o);
  detail::correct_with(x, P, PHt, in);
}

/// A velocity measured `lag` > 0 before the state's stamp (a message that arrived after the
/// track had moved on), as a measurement of the state at its stamp: under eq:model_info run
/// backward, v(t - lag) = v - lag a - w_v + lag w_a with eq:pred's noise of the interval
/// (w ~ N(0, diag(q) lag)), so H = [0 I -lag I] and diag(q_v + lag^2 q_a) lag is added to R.
/// That noise is taken as independent of the state (a retrodicted measurement; an exact
/// out-of-sequence update would also carry their correlation, which grows with the lag:
/// NeighbourFilterParams::max_velocity_lag bounds it). `PHt` receives P H^T for correct_late.
template <typename T, typename Tq>
Innovation<T> late_velocity_innovation(const Vec6T<T>& x, const Mat6T<T>& P, const Vec6T<Tq>& q,
                                       double lag, const Vec2T<T>& z, const Mat2T<T>& R,
                                       Mat62T<T>& PHt) {
  const T l(lag);
  PHt = P.template middleCols<2>(2) - l * P.template middleCols<2>(4);
  Innovation<T> in;
  in.nu = z - (x.template segment<2>(2) - l * x.template segment<2>(4));
  in.S = PHt.template middleRows<2>(2) - l * PHt.template middleRows<2>(4) + R;
  in.S(0, 0) += (T(q(2)) + l * l * T(q(4))) * l;
  in.S(1, 1) += (T(q(3)) + l * l * T(q(5))) * l;
  in.S(0, 1) = in.S(1, 0) = T(0.5) * (in.S(0, 1) + in.S(1, 0));
  detail::finish_innovation(in);
  return in;
}

/// The correction of eq:corr1 .. eq:corr3 for a measurement with P H^T = PHt
/// (late_velocity_innovation's), P kept exactly symmetric as in correct.
template <typename T>
void correct_late(Vec6T<T>& x, Mat6T<T>& P, const Mat62T<T>& PHt, const Innovation<T>& in) {
  detail::correct_with(x, P, PHt, in);
}

/// Chi-square quantile with two degrees of freedom: the gate threshold for probability p.
inline double chi2_2dof_quantile(double p) {
  return -2.0 * std::log1p(-p);
}

/// The NIS threshold of a gate probability (check_gate_probability), 0 for no gate: the bank's
/// and the MRSE's. A probability of 1 gives inf, which no NIS exceeds.
inline double gate_threshold(const std::optional<double>& gate_probability) {
  return gate_probability ? chi2_2dof_quantile(*gate_probability) : 0.0;
}

}  // namespace swarmfly
