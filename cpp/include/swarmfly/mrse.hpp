// The focal UAV's own state estimator: the paper's "Enhanced MRSE" (eq:focal_model with its
// H^f and prediction), the self-position it derives from mutual perception, and the earlier
// velocity-only MRSE of horyna2022estimation kept behind the same interface as the Table IV
// baseline. The adaptive fusion with VIO (eq:lambda, eq:lambdat, eq:fusion) is in fusion.hpp.
//
// Every class here is small, copyable and holds the state of ONE agent: the onboard stack
// keeps one instance per agent. Times are absolute stamps [s]; a class predicts itself to
// the stamp of each measurement, so unsynchronized sources (10 Hz UVDAR, 100 Hz IMU, the
// control period) may arrive in any interleaving as long as each stamp is >= the last one.
#pragma once

#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

#include "swarmfly/kalman.hpp"
#include "swarmfly/neighbour_bank.hpp"

namespace swarmfly {

/// One observed neighbour as the focal UAV sees it at one instant (all in the focal frame L).
struct NeighbourObservation {
  std::int64_t id = 0;
  Vec2 p = Vec2::Zero();      ///< neighbour's modelled position in L [m] (its bank track, PRIOR)
  Mat2 p_cov = Mat2::Zero();  ///< covariance of p (may be zero: exactly known neighbour)
  Vec2 v = Vec2::Zero();      ///< neighbour's modelled / communicated velocity [m/s]
  Mat2 v_cov = Mat2::Zero();  ///< covariance of v (may be zero)
  Vec2 z = Vec2::Zero();      ///< measured relative position, neighbour minus self [m]
  Mat2 R = Mat2::Identity();  ///< covariance of z (SPD)
};

/// The observation of a neighbour from its bank track: pass the track PREDICTED to the
/// measurement time and not yet updated with z (bank.predict(t), then this, then
/// bank.update_position(...)), so that z is not used twice.
inline NeighbourObservation observation_from_track(const Track& prior, const Vec2& z,
                                                   const Mat2& R) {
  NeighbourObservation o;
  o.id = prior.id;
  o.p = prior.x.segment<2>(0);
  o.p_cov = prior.P.block<2, 2>(0, 0);
  o.v = prior.x.segment<2>(2);
  o.v_cov = prior.P.block<2, 2>(2, 2);
  o.z = z;
  o.R = R;
  return o;
}

/// A 2-D pseudo-measurement derived from several neighbours.
struct DerivedMeasurement {
  Vec2 z;    ///< the estimate
  Mat2 R;    ///< its covariance
  int used;  ///< number of neighbours combined
};

/// Self-position x^U from mutual perception: every neighbour i gives x_i = p_i - z_i with
/// covariance C_i = P_i + R_i; the estimates are combined by their information,
/// R_U = (sum C_i^-1)^-1, x^U = R_U sum C_i^-1 x_i. Assumes the errors of p_i, of z_i and
/// between neighbours are independent (see docs/model.md for what that rests on).
/// Returns nothing for an empty list. Throws std::invalid_argument on non-finite input or a
/// non-SPD C_i.
std::optional<DerivedMeasurement> self_position_from_neighbours(
    const std::vector<NeighbourObservation>& obs);

/// What an update did.
enum class MrseStatus : std::int8_t {
  Applied = 0,  ///< predicted to the stamp and corrected
  Gated = 1,    ///< NIS beyond the gate: rejected (the prediction to the stamp stays)
  Skipped = 2,  ///< nothing to apply (no usable neighbour)
};

struct MrseUpdate {
  MrseStatus status = MrseStatus::Skipped;
  double nis = std::numeric_limits<double>::quiet_NaN();
};

/// Parameters of the Enhanced MRSE (eq:focal_model).
struct EnhancedMrseParams {
  /// Time constant tau [s] of the first-order velocity response, e_d = exp(-dt / tau).
  double tau = 0.5;
  /// A(2,4) = A(3,5) = dt as eq:focal_model writes it (true, the default). That A counts a
  /// commanded acceleration twice (once through e_d, once through the acceleration state);
  /// false sets those two entries to 0, which is the consistent discretisation of a
  /// first-order velocity response (docs/model.md has the measured difference).
  bool velocity_from_acceleration = true;
  /// Diagonal of Q as a rate for [x, y, vx, vy, ax, ay]; the prediction adds diag(q) * dt.
  Vec6 process_noise = (Vec6() << 0.01, 0.01, 0.05, 0.05, 1.0, 1.0).finished();
  /// Diagonal of the initial P.
  Vec6 initial_covariance = (Vec6() << 0.01, 0.01, 0.01, 0.01, 0.1, 0.1).finished();
  /// Mahalanobis gate on the self-position (x^U) updates: rejected when the NIS exceeds the
  /// chi-square(2) quantile of this probability. No value: no gate. IMU is never gated.
  std::optional<double> gate_probability = 0.9999;

  void validate() const;
};

/// The focal-UAV linear Kalman filter of eq:focal_model: state [x, y, vx, vy, ax, ay] in L,
///   x_k = A x_{k-1} + B u_k + w_k,  u_k = v_d,  e_d = exp(-dt / tau),
/// with A, B exactly as the paper writes them, measurements by H^f (h_p: self-position x^U,
/// h_a: IMU lateral acceleration) and corrections eq:corr1 .. eq:corr3 (kalman.hpp).
class EnhancedMrse {
 public:
  /// Starts at stamp t0 with state x0 and P = diag(initial_covariance).
  explicit EnhancedMrse(const EnhancedMrseParams& params = {}, double t0 = 0.0,
                        const Vec6& x0 = Vec6::Zero());

  /// The input u = v_d held from now on (zero-order hold) until the next set_input().
  void set_input(const Vec2& v_d);
  /// Prediction to t (eq:focal_model prediction) with the held input. t >= stamp().
  void predict(double t);
  /// set_input(v_d) then predict(t): v_d is held over (stamp(), t] and afterwards.
  void predict(double t, const Vec2& v_d);

  /// h_p = 1: a self-position measurement x^U [m] with covariance R.
  MrseUpdate update_position(double t, const Vec2& z, const Mat2& R);
  /// h_a = 1: IMU lateral acceleration [m/s^2] with covariance R.
  MrseUpdate update_acceleration(double t, const Vec2& a, const Mat2& R);
  /// x^U from self_position_from_neighbours(obs), then update_position. Skipped if obs empty.
  MrseUpdate update_neighbours(double t, const std::vector<NeighbourObservation>& obs);

  /// predict(t, v_d), update_acceleration() and update_neighbours() without their argument
  /// checks, for a caller that has validated what they check (t >= stamp(), finite values,
  /// SPD R, PSD neighbour covariances): the onboard stack validates its whole frame once and
  /// feeds the MRSE its own bank's priors. Same results as the checked calls.
  void predict_unchecked(double t, const Vec2& v_d);
  MrseUpdate update_acceleration_unchecked(double t, const Vec2& a, const Mat2& R);
  MrseUpdate update_neighbours_unchecked(double t, const std::vector<NeighbourObservation>& obs);

  double stamp() const { return t_; }
  const Vec6& state() const { return x_; }
  const Mat6& covariance() const { return P_; }
  const Vec2& input() const { return u_; }
  const EnhancedMrseParams& params() const { return params_; }
  void reset(double t0, const Vec6& x0, const Mat6& P0);

 private:
  void predict_to(double t);  ///< predict(t) after its check

  EnhancedMrseParams params_;
  double gate_ = 0.0;  ///< NIS threshold; <= 0: no gate
  double t_ = 0.0;
  Vec6 x_ = Vec6::Zero();
  Mat6 P_ = Mat6::Identity();
  Vec2 u_ = Vec2::Zero();
};

/// A and B of eq:focal_model for a step dt (exposed for tests and the NumPy reference).
Mat6 focal_transition(double dt, double tau, bool velocity_from_acceleration = true);
Eigen::Matrix<double, 6, 2> focal_input(double dt, double tau);

/// Parameters of the velocity-only MRSE (horyna2022estimation, as taken here; docs/model.md).
struct VelocityMrseParams {
  /// Diagonal of Q as a rate of the constant-acceleration model (kalman.hpp transition()).
  Vec6 process_noise = (Vec6() << 0.0, 0.0, 0.05, 0.05, 1.0, 1.0).finished();
  Vec6 initial_covariance = (Vec6() << 0.01, 0.01, 0.01, 0.01, 0.1, 0.1).finished();
  /// Shortest time span [s] between the two relative positions of one neighbour that are
  /// differenced into a relative velocity.
  double baseline = 0.5;
  /// A neighbour's anchor older than this [s] is discarded (restart the difference).
  double max_baseline = 2.0;
  std::optional<double> gate_probability = 0.9999;

  void validate() const;
};

/// The earlier MRSE: the focal UAV's lateral velocity from observed neighbours and their
/// velocities, v_self = v_i - (z_i(t) - z_i(t - T)) / T, fused with the IMU in a
/// constant-acceleration LKF; no input model, no position measurement: the position in
/// state() is the integral of the velocity estimate (its covariance grows accordingly).
class VelocityMrse {
 public:
  explicit VelocityMrse(const VelocityMrseParams& params = {}, double t0 = 0.0,
                        const Vec6& x0 = Vec6::Zero());

  void set_input(const Vec2& v_d);  ///< accepted for the common interface; not used
  void predict(double t);
  void predict(double t, const Vec2& v_d);

  /// A self-velocity measurement [m/s] with covariance R (h_v = 1).
  MrseUpdate update_velocity(double t, const Vec2& v, const Mat2& R);
  MrseUpdate update_acceleration(double t, const Vec2& a, const Mat2& R);
  /// Differences each neighbour's relative position against its anchor (>= baseline old),
  /// combines the self-velocities by information and applies update_velocity.
  MrseUpdate update_neighbours(double t, const std::vector<NeighbourObservation>& obs);

  double stamp() const { return t_; }
  const Vec6& state() const { return x_; }
  const Mat6& covariance() const { return P_; }
  const VelocityMrseParams& params() const { return params_; }
  void reset(double t0, const Vec6& x0, const Mat6& P0);

 private:
  struct Anchor {
    std::int64_t id;
    double t;
    Vec2 z;
    Mat2 R;
  };
  VelocityMrseParams params_;
  double gate_ = 0.0;
  double t_ = 0.0;
  Vec6 x_ = Vec6::Zero();
  Mat6 P_ = Mat6::Identity();
  std::vector<Anchor> anchors_;  ///< sorted by id
};

/// A whole event log through one filter (structure of arrays, time-ordered rows).
/// kind[i]: 0 input v_d (z = v_d; predict to t then hold), 1 self-position (z, R),
/// 2 acceleration (z, R), 3 velocity (z, R; VelocityMrse only), 4 neighbour observation
/// (id, nb_p, nb_p_cov, nb_v, nb_v_cov, z, R; consecutive kind-4 rows with the same t form
/// one update_neighbours call). Arrays: t, kind, id (n); z, nb_p, nb_v (n x 2); R,
/// nb_p_cov, nb_v_cov (n x 2 x 2), all row-major. nb_* may be null when no kind-4 row.
struct MrseEventLog {
  std::size_t n = 0;
  const double* t = nullptr;
  const std::int8_t* kind = nullptr;
  const std::int64_t* id = nullptr;
  const double* z = nullptr;
  const double* R = nullptr;
  const double* nb_p = nullptr;
  const double* nb_p_cov = nullptr;
  const double* nb_v = nullptr;
  const double* nb_v_cov = nullptr;
};

/// Row i: state and covariance just after row i, the NIS and MrseStatus of its update
/// (NaN / Skipped for inputs and the non-last rows of a neighbour group).
struct MrseReplayResult {
  std::vector<double> state;       ///< n x 6
  std::vector<double> covariance;  ///< n x 6 x 6
  std::vector<double> nis;         ///< n
  std::vector<std::int8_t> status;
};

MrseReplayResult replay_enhanced(const EnhancedMrseParams& params, double t0, const Vec6& x0,
                                 const MrseEventLog& log);
MrseReplayResult replay_velocity(const VelocityMrseParams& params, double t0, const Vec6& x0,
                                 const MrseEventLog& log);

}  // namespace swarmfly
