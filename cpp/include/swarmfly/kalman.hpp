// Kalman filter primitives of the paper's neighbour model (eq:model .. eq:pred).
//
// State layout everywhere: [x, y, vx, vy, ax, ay] (SI units, frame L of the focal UAV).
// The functions are templates on the scalar so that the same code runs with double in
// the filter bank and with ceres::Jet inside the Q/R tuner's cost (one filter, not two).
#pragma once

#include <Eigen/Core>
#include <cmath>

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
}  // namespace detail

/// Prediction of eq:pred for a variable dt: x <- A x, P <- A P A^T + diag(q) dt.
/// q is a rate (per second), so the result does not depend on how the interval is split.
template <typename T, typename Tq>
void predict(Vec6T<T>& x, Mat6T<T>& P, const Vec6T<Tq>& q, double dt) {
  detail::apply_transition_rows<T>(x, dt);
  const T h(dt), h2(0.5 * dt * dt);
  // M = A P (the rows of A applied to each column of P), then P = A M^T = A P^T A^T, which
  // is A P A^T as P is symmetric: row r of A applied to column c of M^T, i.e. to row c of M.
  Mat6T<T> M;
  for (int c = 0; c < 6; ++c) {
    M(0, c) = P(0, c) + (h * P(2, c) + h2 * P(4, c));
    M(1, c) = P(1, c) + (h * P(3, c) + h2 * P(5, c));
    M(2, c) = P(2, c) + h * P(4, c);
    M(3, c) = P(3, c) + h * P(5, c);
    M(4, c) = P(4, c);
    M(5, c) = P(5, c);
  }
  for (int c = 0; c < 6; ++c) {
    P(0, c) = M(c, 0) + (h * M(c, 2) + h2 * M(c, 4));
    P(1, c) = M(c, 1) + (h * M(c, 3) + h2 * M(c, 5));
    P(2, c) = M(c, 2) + h * M(c, 4);
    P(3, c) = M(c, 3) + h * M(c, 5);
    P(4, c) = M(c, 4);
    P(5, c) = M(c, 5);
  }
  for (int i = 0; i < 6; ++i) P(i, i) += T(q(i)) * T(dt);
}

/// Innovation of a 2-D measurement of the rows starting at `rows`.
template <typename T>
struct Innovation {
  Vec2T<T> nu;    ///< z - H x
  Mat2T<T> S;     ///< H P H^T + R
  Mat2T<T> Sinv;  ///< S^-1
  T nis;          ///< nu^T S^-1 nu (normalized innovation squared)
};

template <typename T, typename Tz, typename TR>
Innovation<T> innovation(const Vec6T<T>& x, const Mat6T<T>& P, Observed rows, const Vec2T<Tz>& z,
                         const Mat2T<TR>& R) {
  const int o = static_cast<int>(rows);
  Innovation<T> in;
  in.nu = z.template cast<T>() - x.template segment<2>(o);
  in.S = P.template block<2, 2>(o, o) + R.template cast<T>();
  const T det = in.S(0, 0) * in.S(1, 1) - in.S(0, 1) * in.S(1, 0);
  in.Sinv(0, 0) = in.S(1, 1) / det;
  in.Sinv(1, 1) = in.S(0, 0) / det;
  in.Sinv(0, 1) = -in.S(0, 1) / det;
  in.Sinv(1, 0) = -in.S(1, 0) / det;
  in.nis = in.nu.dot(in.Sinv * in.nu);
  return in;
}

/// Correction of eq:corr1 .. eq:corr3 with a given innovation. The covariance update is
/// written P - K S K^T, which equals eq:corr3 (and the Joseph form) for the optimal gain
/// and is symmetric by construction; it is re-symmetrized against rounding.
template <typename T>
void correct(Vec6T<T>& x, Mat6T<T>& P, Observed rows, const Innovation<T>& in) {
  const int o = static_cast<int>(rows);
  const Mat62T<T> PHt = P.template middleCols<2>(o);
  const Mat62T<T> K = PHt * in.Sinv;
  x += K * in.nu;
  // P <- sym(P - K PHt^T), sym(M) = (M + M^T) / 2, one entry pair at a time.
  for (int j = 0; j < 6; ++j)
    for (int i = 0; i <= j; ++i) {
      const T a = P(i, j) - (K(i, 0) * PHt(j, 0) + K(i, 1) * PHt(j, 1));
      const T b = P(j, i) - (K(j, 0) * PHt(i, 0) + K(j, 1) * PHt(i, 1));
      P(i, j) = P(j, i) = T(0.5) * (a + b);
    }
}

/// Chi-square quantile with two degrees of freedom: the gate threshold for probability p.
inline double chi2_2dof_quantile(double p) {
  return -2.0 * std::log1p(-p);
}

}  // namespace swarmfly
