#include "swarmfly/fusion.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "swarmfly/check.hpp"

namespace swarmfly {

void AdaptiveFusionParams::validate() const {
  check_positive("rate", rate);
  check_positive("max_features", max_features);
  if (!(age_average_time > 0.0))  // infinity allowed: the plain mean
    fail("age_average_time", "must be > 0 (inf for the plain mean), got " + fmt(age_average_time));
  check_positive("initial_age_average", initial_age_average);
  check_range("initial_lambda", initial_lambda, 0.0, 1.0);
}

namespace {
// eq:lambdat: (c_f / C_f) * (sum t_i / (t_A C_f)).
double lambda_estimate_unchecked(double c_f, double C_f, double age_sum, double t_A) {
  // No features (or no age) is no confidence: 0, where 0 * inf had given NaN for an
  // age_sum / (t_A C_f) that overflows (the same value, bit for bit, everywhere else).
  if (c_f == 0.0 || age_sum == 0.0) return 0.0;
  return (c_f / C_f) * (age_sum / (t_A * C_f));
}

// eq:lambda: move by q dt towards lambda_e; the last step is shortened to land on it.
double lambda_step_unchecked(double lambda_prev, double lambda_e, double q, double dt) {
  const double step = q * dt;
  const double next = lambda_prev + std::clamp(lambda_e - lambda_prev, -step, step);
  return std::clamp(next, 0.0, 1.0);
}
}  // namespace

double lambda_estimate(double c_f, double C_f, double age_sum, double t_A) {
  check_nonnegative("c_f", c_f);
  check_positive("C_f", C_f);
  check_nonnegative("age_sum", age_sum);
  check_positive("t_A", t_A);
  return lambda_estimate_unchecked(c_f, C_f, age_sum, t_A);
}

double lambda_step(double lambda_prev, double lambda_e, double q, double dt) {
  check_finite("lambda_prev", lambda_prev);
  check_finite("lambda_e", lambda_e);
  check_positive("q", q);
  check_nonnegative("dt", dt);
  return lambda_step_unchecked(lambda_prev, lambda_e, q, dt);
}

AdaptiveFusion::AdaptiveFusion(const AdaptiveFusionParams& params) : params_(params) {
  params_.validate();
  reset();
}

void AdaptiveFusion::reset() {
  started_ = false;
  prev_vio_ok_ = false;
  age_weight_ = 1.0;
  prev_vio_p_.setZero();
  prev_mrse_p_.setZero();
  out_ = FusedState{};
  out_.lambda = params_.initial_lambda;
  out_.lambda_e = params_.initial_lambda;
  out_.t_A = params_.initial_age_average;
}

FusedState AdaptiveFusion::step(double dt, const VioFrame& vio, const Vec6& mrse) {
  check_nonnegative("dt", dt);
  check_magnitude("mrse", mrse);
  if (vio.count < 0) fail("vio.count", "must be >= 0, got " + std::to_string(vio.count));
  if (static_cast<double>(vio.count) > params_.max_features)
    fail("vio.count", "must be <= max_features C_f = " + fmt(params_.max_features) + ", got " +
                          std::to_string(vio.count));
  check_nonnegative("vio.age_sum", vio.age_sum);
  if (vio.ok) {
    check_magnitude("vio.p", vio.p);
    check_magnitude("vio.v", vio.v);
    check_magnitude("vio.a", vio.a);
  }
  // t_A > 0 and the lambdas stay finite by construction, so the checks of lambda_estimate
  // and lambda_step hold.
  return step_unchecked(dt, vio, mrse);
}

const FusedState& AdaptiveFusion::step_unchecked(double dt, const VioFrame& vio, const Vec6& mrse) {
  if (!started_) dt = 0.0;

  // t_A: running average of the mean track age over the frames that have features.
  FusedState out = out_;
  if (vio.ok && vio.count > 0) {
    const double mean_age = vio.age_sum / vio.count;
    // The prior initial_age_average counts as the average's first sample.
    // The exponential weight is kept for the last dt: the onboard stack's dt is the control
    // period nearly every step, and expm1 of the same argument is the same double.
    if (!std::isinf(params_.age_average_time) && dt != w_dt_) {
      w_dt_ = dt;
      w_ = -std::expm1(-dt / params_.age_average_time);
    }
    const double w = std::isinf(params_.age_average_time) ? 1.0 / (age_weight_ += 1.0) : w_;
    out.t_A += w * (mean_age - out.t_A);
  }
  // Floored only against a division by zero: the floor had been 1e-3 of the prior, which a
  // prior of 1e4 s pinned at 10 s for good (t_A 2 s gave lambda_e 0.16 for eq:lambdat's 0.81).
  const double t_A = std::max(out.t_A, kAgeAverageFloor);

  // eq:lambdat (0 when VIO is declared failed), clipped to [0, 1]; then eq:lambda.
  out.lambda_e =
      vio.ok
          ? std::clamp(lambda_estimate_unchecked(vio.count, params_.max_features, vio.age_sum, t_A),
                       0.0, 1.0)
          : 0.0;
  out.lambda =
      started_ ? lambda_step_unchecked(out_.lambda, out.lambda_e, params_.rate, dt) : out_.lambda;
  const double lam = out.lambda;

  // eq:fusion. A failed VIO has no output: its terms take the MRSE's (weight 1 - 0). The
  // first frame after a failure re-anchors the VIO increment (VINS-Mono restarts its frame).
  const Vec2 p_m = mrse.segment<2>(0);
  const Vec2 v_m = mrse.segment<2>(2);
  const Vec2 a_m = mrse.segment<2>(4);
  if (!started_) {
    out.p = vio.ok ? Vec2(lam * vio.p + (1.0 - lam) * p_m) : p_m;
  } else {
    const Vec2 dp_m = p_m - prev_mrse_p_;
    const Vec2 dp_v = (vio.ok && prev_vio_ok_) ? Vec2(vio.p - prev_vio_p_) : dp_m;
    out.p = out_.p + lam * dp_v + (1.0 - lam) * dp_m;
  }
  out.v = vio.ok ? Vec2(lam * vio.v + (1.0 - lam) * v_m) : v_m;
  out.a = vio.ok ? Vec2(lam * vio.a + (1.0 - lam) * a_m) : a_m;

  prev_mrse_p_ = p_m;
  if (vio.ok) prev_vio_p_ = vio.p;
  prev_vio_ok_ = vio.ok;
  started_ = true;
  out_ = out;
  return out_;
}

}  // namespace swarmfly
