#include "swarmfly/mrse.hpp"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <type_traits>

#include "swarmfly/check.hpp"

namespace swarmfly {

namespace {
// A filter's state covariance as its initial_covariance: entries at most kMaxVariance (1e30);
// P0 = 1e300 I had predicted to inf and updated the state to NaN, reported as applied.
void check_state_covariance(const char* field, const Mat6& P) {
  const double amax = P.cwiseAbs().maxCoeff();
  if (!(amax <= kMaxVariance))
    fail(field,
         "entries must be at most 1e30 in magnitude (a prediction's variance would overflow "
         "its innovation's determinant), got " +
             fmt(amax));
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void check_time(double t, double stamp) {
  check_time_stamp("t", t);
  if (t < stamp)
    fail("t", "must not go back in time: " + fmt(t) + " < the filter's stamp " + fmt(stamp) +
                  " (negative dt)");
}

void check_observation(const NeighbourObservation& o) {
  check_magnitude("obs.p", o.p);
  check_magnitude("obs.v", o.v);
  check_magnitude("obs.z", o.z);
  check_psd2("obs.p_cov", o.p_cov);
  check_psd2("obs.v_cov", o.v_cov);
  check_covariance2("obs.R", o.R);
}

// Information-weighted combination of per-neighbour estimates x_i with covariances C_i.
struct InfoSum {
  Mat2 info = Mat2::Zero();
  Vec2 vec = Vec2::Zero();
  int n = 0;
  void add(const Vec2& x, const Mat2& C) {
    const Mat2 Ci = C.inverse();
    info += Ci;
    vec += Ci * x;
    ++n;
  }
  std::optional<DerivedMeasurement> result() const {
    if (n == 0) return std::nullopt;
    // The summed information of tiny covariances (three R = 2e-154 I) has a determinant
    // beyond the double range, and its inverse had been 0 (x^U at the origin, R_U = 0): then
    // it is inverted scaled by its largest entry. Otherwise the plain inverse, as before.
    const double det = info(0, 0) * info(1, 1) - info(0, 1) * info(1, 0);
    Mat2 R;
    if (std::isfinite(det) && det >= std::numeric_limits<double>::min()) {
      R = info.inverse();
    } else {
      const double s = info.cwiseAbs().maxCoeff();
      R = (info / s).inverse() / s;
    }
    R = (0.5 * (R + R.transpose())).eval();  // eval: R's transpose aliases R
    return DerivedMeasurement{R * vec, R, n};
  }
};

// x = A x + B u, P = A P A^T + diag(q) dt, then symmetrized, with A and B of
// eq:focal_model for e_d = ed = exp(-dt / tau) used through their structure: A is the identity plus
// the dt, dt^2/2 and e_d entries, B has only 1 - e_d. The sums are those of the dense Eigen
// expressions (x_ = A x_ + B u_; P_ = A P_ A^T) term by term in the same order, the terms
// left out being exact zeros, so the result is bit for bit the dense one at a quarter of the
// multiplications: A x, B u and A P add k = 0..5 in turn; the outer product (A P) A^T is
// evaluated coefficient-wise and adds pairwise, (t0 + (t1 + t2)) + (t3 + (t4 + t5)), which
// differs from in-turn only in column 1. kVfa is velocity_from_acceleration (A(2,4) = A(3,5)
// = dt), a template argument so that the column loop has no branch.
template <bool kVfa>
void focal_predict(Vec6& x, Mat6& P, const Vec2& u, const Vec6& q, double dt, double ed) {
  const double h = dt, h2 = 0.5 * dt * dt;
  const double b = 1.0 - ed;
  // Rows 0, 1 of A: position from (p, v, a); rows 2, 3: velocity from (v, a) (x and y at once).
  const Vec2 v =
      kVfa ? Vec2(ed * x.segment<2>(2) + h * x.segment<2>(4)) : Vec2(ed * x.segment<2>(2));
  x.head<2>() = x.head<2>() + h * x.segment<2>(2) + h2 * x.segment<2>(4);
  x.segment<2>(2) = v + b * u;
  const Vec6 qdt = q * dt;  // before P is written: q cannot alias it then
  // Column c of M = A P (rows 0, 1 read the old rows 2, 3).
  auto rows_of_A = [&](int c) {
    Vec6 m = P.col(c);
    m.segment<2>(0) = m.segment<2>(0) + h * m.segment<2>(2) + h2 * m.segment<2>(4);
    if (kVfa)
      m.segment<2>(2) = ed * m.segment<2>(2) + h * m.segment<2>(4);
    else
      m.segment<2>(2) = ed * m.segment<2>(2);
    return m;
  };
  // (A P) A^T: column j of the result is row j of A applied to the columns of M; columns
  // j, j + 2, j + 4 of M make the same columns of the result, so M is formed three columns
  // at a time and never stored.
  {
    const Vec6 m4 = rows_of_A(4), m2 = rows_of_A(2), m0 = rows_of_A(0);
    P.col(4) = m4;
    P.col(2) = kVfa ? Vec6(ed * m2 + h * m4) : Vec6(ed * m2);
    P.col(0) = m0 + h * m2 + h2 * m4;
  }
  {
    const Vec6 m5 = rows_of_A(5), m3 = rows_of_A(3), m1 = rows_of_A(1);
    P.col(5) = m5;
    P.col(3) = kVfa ? Vec6(ed * m3 + h * m5) : Vec6(ed * m3);
    P.col(1) = m1 + (h * m3 + h2 * m5);  // pairwise, see above
  }
  P.diagonal() += qdt;
  // Exactly symmetric: the lower triangle mirrored onto the upper one (as the neighbour
  // model's predict and correct do; P enters symmetric, so this is A P A^T + Q up to rounding).
  detail::mirror_lower(P);
}

// Shared update: predict to t (done by the caller), gate, correct.
MrseUpdate kalman_update(Vec6& x, Mat6& P, Observed rows, const Vec2& z, const Mat2& R,
                         double gate) {
  const Innovation<double> in = innovation(x, P, rows, z, R);
  if (gate > 0.0 && in.nis > gate) return {MrseStatus::Gated, in.nis};
  correct(x, P, rows, in);
  return {MrseStatus::Applied, in.nis};
}

// predict(t, v_d) of both filters: set_input(v_d) then predict(t), after the stamp check.
template <typename Filter>
void predict_with_input(Filter& f, double stamp, double t, const Vec2& v_d) {
  check_time(t, stamp);
  f.set_input(v_d);
  f.predict(t);
}

// The checked measurement update both filters share: check the stamp and the measurement,
// predict the filter f to t, then gate and correct its state x, P.
template <typename Filter>
MrseUpdate checked_update(Filter& f, Vec6& x, Mat6& P, double stamp, double t, Observed rows,
                          const char* z_field, const Vec2& z, const Mat2& R, double gate) {
  check_time(t, stamp);
  check_magnitude(z_field, z);
  check_covariance2("R", R);
  f.predict(t);
  return kalman_update(x, P, rows, z, R, gate);
}

}  // namespace

// ---------------------------------------------------------------- self-position x^U

std::optional<DerivedMeasurement> self_position_from_neighbours(
    const std::vector<NeighbourObservation>& obs) {
  InfoSum sum;
  for (const NeighbourObservation& o : obs) {
    check_observation(o);
    const Mat2 C = o.p_cov + o.R;
    check_covariance2("obs.p_cov + obs.R", C);
    sum.add(o.p - o.z, C);
  }
  return sum.result();
}

namespace {
std::optional<DerivedMeasurement> self_position_unchecked(
    const std::vector<NeighbourObservation>& obs) {
  InfoSum sum;
  for (const NeighbourObservation& o : obs) sum.add(o.p - o.z, o.p_cov + o.R);
  return sum.result();
}
}  // namespace

// ---------------------------------------------------------------- focal model

Mat6 focal_transition(double dt, double tau, bool velocity_from_acceleration) {
  const double ed = std::exp(-dt / tau);
  Mat6 A = transition<double>(dt);
  A(2, 2) = ed;
  A(3, 3) = ed;
  if (!velocity_from_acceleration) {
    A(2, 4) = 0.0;
    A(3, 5) = 0.0;
  }
  return A;
}

Eigen::Matrix<double, 6, 2> focal_input(double dt, double tau) {
  const double ed = std::exp(-dt / tau);
  Eigen::Matrix<double, 6, 2> B = Eigen::Matrix<double, 6, 2>::Zero();
  B(2, 0) = 1.0 - ed;
  B(3, 1) = 1.0 - ed;
  return B;
}

void EnhancedMrseParams::validate() const {
  check_positive("tau", tau);
  check_variances("process_noise", process_noise, false);
  check_variances("initial_covariance", initial_covariance, true);
  check_gate_probability(gate_probability);
}

EnhancedMrse::EnhancedMrse(const EnhancedMrseParams& params, double t0, const Vec6& x0)
    : params_(params) {
  params_.validate();
  gate_ = gate_threshold(params_.gate_probability);
  reset(t0, x0, params_.initial_covariance.asDiagonal());
}

void EnhancedMrse::reset(double t0, const Vec6& x0, const Mat6& P0) {
  check_time_stamp("t0", t0);
  check_magnitude("x0", x0);
  check_covariance_psd("P0", P0);
  check_state_covariance("P0", P0);
  t_ = t0;
  x_ = x0;
  P_ = 0.5 * (P0 + P0.transpose());
  u_.setZero();
}

void EnhancedMrse::set_input(const Vec2& v_d) {
  check_magnitude("v_d", v_d);
  u_ = v_d;
}

void EnhancedMrse::predict(double t) {
  check_time(t, t_);
  predict_to(t);
}

void EnhancedMrse::predict_to(double t) {
  const double dt = t - t_;
  if (dt <= 0.0) return;
  // eq:focal_model prediction: x = A x + B u, P = A P A^T + Q (Q = diag(q) dt).
  // (No cache of e_d for a repeated dt: the stack's MRSE steps, stamp - stamp, repeat no
  // double; measured, every call missed.)
  const double ed = std::exp(-dt / params_.tau);
  if (params_.velocity_from_acceleration)
    focal_predict<true>(x_, P_, u_, params_.process_noise, dt, ed);
  else
    focal_predict<false>(x_, P_, u_, params_.process_noise, dt, ed);
  t_ = t;
}

void EnhancedMrse::predict_unchecked(double t, const Vec2& v_d) {
  u_ = v_d;
  predict_to(t);
}

MrseUpdate EnhancedMrse::update_acceleration_unchecked(double t, const Vec2& a, const Mat2& R) {
  predict_to(t);
  return kalman_update(x_, P_, Observed::Acceleration, a, R, 0.0);
}

MrseUpdate EnhancedMrse::update_neighbours_unchecked(double t,
                                                     const std::vector<NeighbourObservation>& obs) {
  predict_to(t);
  const std::optional<DerivedMeasurement> m = self_position_unchecked(obs);
  if (!m) return {MrseStatus::Skipped, kNaN};
  return kalman_update(x_, P_, Observed::Position, m->z, m->R, gate_);
}

void EnhancedMrse::predict(double t, const Vec2& v_d) {
  predict_with_input(*this, t_, t, v_d);
}

MrseUpdate EnhancedMrse::update_position(double t, const Vec2& z, const Mat2& R) {
  return checked_update(*this, x_, P_, t_, t, Observed::Position, "z", z, R, gate_);
}

MrseUpdate EnhancedMrse::update_acceleration(double t, const Vec2& a, const Mat2& R) {
  return checked_update(*this, x_, P_, t_, t, Observed::Acceleration, "a", a, R, 0.0);
}

MrseUpdate EnhancedMrse::update_neighbours(double t, const std::vector<NeighbourObservation>& obs) {
  check_time(t, t_);
  const std::optional<DerivedMeasurement> m = self_position_from_neighbours(obs);
  if (!m) {
    predict(t);
    return {MrseStatus::Skipped, kNaN};
  }
  return update_position(t, m->z, m->R);
}

// ---------------------------------------------------------------- velocity-only MRSE

void VelocityMrseParams::validate() const {
  check_variances("process_noise", process_noise, false);
  check_variances("initial_covariance", initial_covariance, true);
  check_positive("baseline", baseline);
  check_positive("max_baseline", max_baseline);
  if (max_baseline < baseline)
    fail("max_baseline", "must be >= baseline (" + fmt(baseline) + "), got " + fmt(max_baseline));
  check_gate_probability(gate_probability);
}

VelocityMrse::VelocityMrse(const VelocityMrseParams& params, double t0, const Vec6& x0)
    : params_(params) {
  params_.validate();
  gate_ = gate_threshold(params_.gate_probability);
  reset(t0, x0, params_.initial_covariance.asDiagonal());
}

void VelocityMrse::reset(double t0, const Vec6& x0, const Mat6& P0) {
  check_time_stamp("t0", t0);
  check_magnitude("x0", x0);
  check_covariance_psd("P0", P0);
  check_state_covariance("P0", P0);
  t_ = t0;
  x_ = x0;
  P_ = 0.5 * (P0 + P0.transpose());
  anchors_.clear();
}

void VelocityMrse::set_input(const Vec2& v_d) {
  check_magnitude("v_d", v_d);
}

void VelocityMrse::predict(double t) {
  check_time(t, t_);
  const double dt = t - t_;
  if (dt <= 0.0) return;
  swarmfly::predict(x_, P_, params_.process_noise, dt);
  t_ = t;
}

void VelocityMrse::predict(double t, const Vec2& v_d) {
  predict_with_input(*this, t_, t, v_d);
}

MrseUpdate VelocityMrse::update_velocity(double t, const Vec2& v, const Mat2& R) {
  return checked_update(*this, x_, P_, t_, t, Observed::Velocity, "v", v, R, gate_);
}

MrseUpdate VelocityMrse::update_acceleration(double t, const Vec2& a, const Mat2& R) {
  return checked_update(*this, x_, P_, t_, t, Observed::Acceleration, "a", a, R, 0.0);
}

MrseUpdate VelocityMrse::update_neighbours(double t, const std::vector<NeighbourObservation>& obs) {
  check_time(t, t_);
  for (const NeighbourObservation& o : obs) check_observation(o);
  // Forget anchors too old to difference against.
  anchors_.erase(std::remove_if(anchors_.begin(), anchors_.end(),
                                [&](const Anchor& a) { return t - a.t > params_.max_baseline; }),
                 anchors_.end());
  InfoSum sum;
  for (const NeighbourObservation& o : obs) {
    auto it = std::lower_bound(anchors_.begin(), anchors_.end(), o.id,
                               [](const Anchor& a, std::int64_t id) { return a.id < id; });
    if (it == anchors_.end() || it->id != o.id) {
      anchors_.insert(it, Anchor{o.id, t, o.z, o.R});
      continue;
    }
    const double T = t - it->t;
    if (T < params_.baseline) continue;
    // Self-velocity = neighbour velocity - relative velocity over the window; the window's
    // two relative positions are independent, so Var(dz / T) = (R_now + R_anchor) / T^2.
    const Vec2 v_self = o.v - (o.z - it->z) / T;
    const Mat2 C = o.v_cov + (o.R + it->R) / (T * T);
    sum.add(v_self, C);
    *it = Anchor{o.id, t, o.z, o.R};
  }
  const std::optional<DerivedMeasurement> m = sum.result();
  if (!m) {
    predict(t);
    return {MrseStatus::Skipped, kNaN};
  }
  return update_velocity(t, m->z, m->R);
}

// ---------------------------------------------------------------- replay

namespace {

template <typename Filter>
MrseReplayResult replay_impl(Filter& f, const MrseEventLog& log, bool velocity_rows) {
  const std::size_t n = log.n;
  MrseReplayResult r;
  r.state.assign(6 * n, kNaN);
  r.covariance.assign(36 * n, kNaN);
  r.nis.assign(n, kNaN);
  r.status.assign(n, static_cast<std::int8_t>(MrseStatus::Skipped));
  auto vec2 = [](const double* p, std::size_t i) { return Vec2(p[2 * i], p[2 * i + 1]); };
  auto mat2 = [](const double* p, std::size_t i) {
    Mat2 m;
    m << p[4 * i], p[4 * i + 1], p[4 * i + 2], p[4 * i + 3];
    return m;
  };
  auto store = [&](std::size_t i) {
    Eigen::Map<Vec6>(r.state.data() + 6 * i) = f.state();
    Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(r.covariance.data() + 36 * i) =
        f.covariance();
  };
  std::vector<NeighbourObservation> group;
  std::size_t i = 0;
  while (i < n) {
    const int kind = log.kind[i];
    const double t = log.t[i];
    MrseUpdate u;
    std::size_t last = i;
    if (kind == 0) {
      f.predict(t, vec2(log.z, i));
    } else if (kind == 2) {
      u = f.update_acceleration(t, vec2(log.z, i), mat2(log.R, i));
    } else if (kind == 1 || kind == 3) {
      if ((kind == 3) != velocity_rows)
        fail("kind", "row " + std::to_string(i) + ": kind " + std::to_string(kind) +
                         " is not a measurement of this filter");
      if constexpr (std::is_same_v<Filter, EnhancedMrse>) {
        u = f.update_position(t, vec2(log.z, i), mat2(log.R, i));
      } else {
        u = f.update_velocity(t, vec2(log.z, i), mat2(log.R, i));
      }
    } else if (kind == 4) {
      if (!log.nb_p || !log.nb_p_cov || !log.nb_v || !log.nb_v_cov)
        fail("nb_p", "neighbour rows need nb_p, nb_p_cov, nb_v and nb_v_cov");
      group.clear();
      std::size_t j = i;
      while (j < n && log.kind[j] == 4 && log.t[j] == t) {
        NeighbourObservation o;
        o.id = log.id[j];
        o.p = vec2(log.nb_p, j);
        o.p_cov = mat2(log.nb_p_cov, j);
        o.v = vec2(log.nb_v, j);
        o.v_cov = mat2(log.nb_v_cov, j);
        o.z = vec2(log.z, j);
        o.R = mat2(log.R, j);
        group.push_back(o);
        ++j;
      }
      u = f.update_neighbours(t, group);
      last = j - 1;
      for (std::size_t k = i; k < last; ++k) store(k);
    } else {
      fail("kind", "row " + std::to_string(i) + ": must be 0..4, got " + std::to_string(kind));
    }
    r.nis[last] = u.nis;
    r.status[last] = static_cast<std::int8_t>(u.status);
    store(last);
    i = last + 1;
  }
  return r;
}

}  // namespace

MrseReplayResult replay_enhanced(const EnhancedMrseParams& params, double t0, const Vec6& x0,
                                 const MrseEventLog& log) {
  EnhancedMrse f(params, t0, x0);
  return replay_impl(f, log, false);
}

MrseReplayResult replay_velocity(const VelocityMrseParams& params, double t0, const Vec6& x0,
                                 const MrseEventLog& log) {
  VelocityMrse f(params, t0, x0);
  return replay_impl(f, log, true);
}

}  // namespace swarmfly
