// Adaptive fusion of VIO with the Enhanced MRSE (eq:lambda, eq:lambdat, eq:fusion).
// Outside the focal LKF, as the paper does it, so either source can be swapped.
#pragma once

#include <limits>

#include "swarmfly/kalman.hpp"

namespace swarmfly {

/// The floor of t_A in eq:lambdat [s], against a division by zero only (a mean track age
/// below a nanosecond never occurs in a frame with features).
constexpr double kAgeAverageFloor = 1e-9;

struct AdaptiveFusionParams {
  /// q of eq:lambda: the rate [1/s] at which lambda moves towards lambda_e.
  double rate = 0.5;
  /// C_f of eq:lambdat: the maximum number of tracked features (VINS-Mono max_cnt).
  double max_features = 200.0;
  /// t_A of eq:lambdat is a running average of the mean track age sum(t_i)/c_f: an
  /// exponential average with this time constant [s] (infinity: the plain mean of all frames).
  double age_average_time = 30.0;
  /// Prior of t_A [s]: its value before any frame, weighted as one frame of the plain mean.
  double initial_age_average = 1.0;
  /// lambda at the first step.
  double initial_lambda = 1.0;

  void validate() const;
};

/// One VIO output (frame L of the agent). When ok is false (VIO declared failed) p, v, a may
/// be NaN and are not used.
struct VioFrame {
  Vec2 p = Vec2::Zero();
  Vec2 v = Vec2::Zero();
  Vec2 a = Vec2::Zero();
  int count = 0;         ///< c_f: currently tracked features
  double age_sum = 0.0;  ///< sum over the tracked features of t_i [s]
  bool ok = true;
};

struct FusedState {
  Vec2 p = Vec2::Zero();
  Vec2 v = Vec2::Zero();
  Vec2 a = Vec2::Zero();
  double lambda = 1.0;    ///< lambda_k of eq:lambda
  double lambda_e = 1.0;  ///< lambda_e of eq:lambdat (clipped to [0, 1])
  double t_A = 1.0;       ///< running average track age used by eq:lambdat [s]
};

/// eq:lambdat: lambda_e = c_f * sum(t_i) / (t_A * C_f^2), NOT clipped. Throws on c_f < 0,
/// C_f <= 0, sum(t_i) < 0, t_A <= 0 or non-finite input.
double lambda_estimate(double c_f, double C_f, double age_sum, double t_A);

/// eq:lambda with the step limited so that lambda stops at lambda_e instead of jumping past
/// it, then clipped to [0, 1]. Throws on dt < 0, q <= 0 or non-finite input.
double lambda_step(double lambda_prev, double lambda_e, double q, double dt);

/// The stateful fusion of one agent: lambda, t_A and the previous VIO and MRSE positions.
class AdaptiveFusion {
 public:
  explicit AdaptiveFusion(const AdaptiveFusionParams& params = {});

  /// One fusion step dt [s] after the previous one (ignored at the first step): updates t_A,
  /// lambda_e (eq:lambdat; 0 when !vio.ok), lambda (eq:lambda) and returns eq:fusion.
  /// mrse is the Enhanced MRSE state [x, y, vx, vy, ax, ay] at the same instant.
  FusedState step(double dt, const VioFrame& vio, const Vec6& mrse);
  /// step() without its argument checks, for a caller that has validated them (dt >= 0,
  /// finite mrse, 0 <= vio.count <= C_f, vio.age_sum >= 0, finite p, v, a where vio.ok):
  /// the onboard stack validates its whole frame once. Same result as step().
  const FusedState& step_unchecked(double dt, const VioFrame& vio, const Vec6& mrse);

  const FusedState& last() const { return out_; }
  bool started() const { return started_; }
  const AdaptiveFusionParams& params() const { return params_; }
  void reset();

 private:
  AdaptiveFusionParams params_;
  bool started_ = false;
  bool prev_vio_ok_ = false;
  double age_weight_ = 1.0;  ///< samples in the plain mean so far (the prior is one)
  Vec2 prev_vio_p_ = Vec2::Zero();
  Vec2 prev_mrse_p_ = Vec2::Zero();
  double w_dt_ = std::numeric_limits<double>::quiet_NaN();  ///< dt of w_ (NaN: none yet)
  double w_ = 0.0;  ///< t_A's weight -expm1(-w_dt_ / age_average_time)
  FusedState out_;
};

}  // namespace swarmfly
