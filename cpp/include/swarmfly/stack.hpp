// The batched onboard stack: every UAV of every world runs its own neighbour filter bank
// (eq:model .. eq:pred), neighbour selection and flocking controller (eq:control ..
// eq:vg), enhanced MRSE with adaptive VIO fusion (eq:focal_model, eq:lambda, eq:lambdat,
// eq:fusion) and, without communication, the velocity estimator of Algorithm 1 (eq:ve).
//
// One call steps B worlds x N agents. The input is a structure of arrays with sparse
// observation lists (M UVDAR rows, K velocity messages), so memory grows with the number
// of observations and tracks, never with N^2. Agents are independent within a step (each
// reads only its own sensor rows and writes only its own state), so the work is split
// over threads by contiguous agent ranges and the result does not depend on the number
// of threads. The order of events inside one control period is documented on
// OnboardStack::step and in docs/model/stack.md.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "swarmfly/flocking.hpp"
#include "swarmfly/fusion.hpp"
#include "swarmfly/kalman.hpp"
#include "swarmfly/mrse.hpp"
#include "swarmfly/neighbour_bank.hpp"
#include "swarmfly/velocity.hpp"

namespace swarmfly {

/// Parameters of the whole stack: the components' own parameter structs plus the few
/// numbers that belong to their wiring.
struct StackParams {
  /// Neighbour selection and flocking law (eq:control .. eq:vg), incl. v_max and a_max.
  FlockingParams flocking;
  /// Enhanced MRSE (eq:focal_model).
  EnhancedMrseParams mrse;
  /// Adaptive VIO fusion (eq:lambda, eq:lambdat, eq:fusion).
  AdaptiveFusionParams fusion;
  /// Neighbour filter bank of every agent (eq:model .. eq:pred).
  NeighbourFilterParams bank;
  /// Filter that tracks a moving target (same model as a neighbour, its own Q/timeout).
  NeighbourFilterParams target = [] {
    NeighbourFilterParams p;
    p.timeout = 5.0;
    return p;
  }();
  /// Standard deviation (m/s^2, per axis) of the IMU lateral acceleration sample (H^f, h_a).
  double imu_sigma = 0.5;
  /// Length [s] assumed for the first period (no previous stamp): the acceleration limit
  /// and the fusion step of the first call use it.
  double nominal_period = 0.1;
  /// Standard deviation (m/s, per axis) claimed for a communicated velocity message.
  double comm_velocity_sigma = 0.3;
  /// Algorithm 1 (eq:ve). Its `flocking` member is ignored: the estimator assumes the
  /// swarm runs this stack's own law (homogeneity), so `flocking` above is used.
  VelocityEstimatorParams velocity;
  /// `velocity` with `flocking` copied in: what every agent's estimator gets.
  VelocityEstimatorParams velocity_params() const {
    VelocityEstimatorParams v = velocity;
    v.flocking = flocking;
    return v;
  }
  /// Without communication: run Algorithm 1 and feed its continued estimates to the bank
  /// as velocity measurements (a restarted one is the bank's own velocity: not fused).
  /// False: no velocity measurements at all without comm.
  bool velocity_estimator = true;
  /// Fuse VIO with MRSE (eq:lambda, eq:fusion). False: the self state is the MRSE alone.
  bool fuse_vio = true;

  void validate() const;
};

/// Non-owning view of one control period's sensor data (SensorFrame of contract C3).
/// Row-major flat arrays; B = n_worlds, N = n_agents, agent indices within a world.
struct SensorFrameView {
  double t = 0.0;  ///< end of the control period [s]
  // UVDAR observations, M rows
  std::size_t n_obs = 0;
  const std::int32_t* obs_world = nullptr;     ///< (M,)
  const std::int32_t* obs_observer = nullptr;  ///< (M,)
  const std::int32_t* obs_observed = nullptr;  ///< (M,) = the observed UAV's id
  const double* obs_t = nullptr;               ///< (M,) stamps, in [0, t]
  const double* obs_z = nullptr;               ///< (M,2) observed - observer, axes of L
  const double* obs_R = nullptr;               ///< (M,2,2) claimed covariance
  // IMU: latest lateral acceleration per agent
  const double* imu_acc = nullptr;  ///< (B,N,2)
  // VIO, in each agent's own frame L
  const double* vio_p = nullptr;            ///< (B,N,2)
  const double* vio_v = nullptr;            ///< (B,N,2)
  const double* vio_a = nullptr;            ///< (B,N,2)
  const std::int32_t* vio_count = nullptr;  ///< (B,N) c_f
  const double* vio_age_sum = nullptr;      ///< (B,N) sum of t_i [s]
  const bool* vio_ok = nullptr;             ///< (B,N)
  // velocity messages, K rows
  std::size_t n_comm = 0;
  const std::int32_t* comm_world = nullptr;     ///< (K,)
  const std::int32_t* comm_receiver = nullptr;  ///< (K,)
  const std::int32_t* comm_sender = nullptr;    ///< (K,)
  const double* comm_t = nullptr;               ///< (K,) stamps, in [0, t]
  const double* comm_v = nullptr;               ///< (K,2) the sender's velocity (its own L axes)
  // goal / target
  const double* goal_L = nullptr;     ///< (B,N,2) static goal in the agent's L, NaN: target
  const double* target_z = nullptr;   ///< (B,N,2) target - agent (rows used where seen)
  const double* target_R = nullptr;   ///< (B,N,2,2)
  const bool* target_seen = nullptr;  ///< (B,N)
};

/// Non-owning view of the output arrays (StackOutput of C3).
struct StackOutputView {
  double* v_cmd = nullptr;               ///< (B,N,2) commanded velocity, acceleration-limited
  double* heading_cmd = nullptr;         ///< (B,N) commanded heading [rad]
  double* p_est = nullptr;               ///< (B,N,2) fused self position in L
  double* v_est = nullptr;               ///< (B,N,2) fused self velocity
  double* lam = nullptr;                 ///< (B,N) fusion lambda
  std::int32_t* n_neighbours = nullptr;  ///< (B,N) |N|, the selected neighbours
};

/// Owning arrays of one output (for C++ users and tests).
struct StackOutput {
  std::vector<double> v_cmd, heading_cmd, p_est, v_est, lam;
  std::vector<std::int32_t> n_neighbours;
  StackOutputView view();
};

/// Everything one agent carries between periods (the state of its onboard computer).
struct AgentState;
/// Scratch of one worker thread during a step (no state between periods).
struct StackScratch;

class OnboardStack {
 public:
  /// comm: velocity messages are used (Algorithm 1 is not run). threads >= 1.
  OnboardStack(int n_worlds, int n_agents, const StackParams& params, bool comm, int threads = 1);
  ~OnboardStack();
  OnboardStack(OnboardStack&&) noexcept;
  OnboardStack& operator=(OnboardStack&&) noexcept;
  OnboardStack(const OnboardStack&) = delete;
  OnboardStack& operator=(const OnboardStack&) = delete;

  /// Validates the whole frame first (throws std::invalid_argument naming the field,
  /// leaving the state untouched), then steps every agent. Order of events per agent in
  /// the period (t_prev, t]:
  ///  1. UVDAR rows and (with comm) velocity messages, merged in stamp order (positions
  ///     before velocities at equal stamps, then by row). Per stamp s: each UVDAR row of a
  ///     live track gives the track's PRIOR position at s and z (-> a self-position sample
  ///     x^U); the track is updated with z + p_self(s), p_self(s) = last fused position +
  ///     last fused velocity * (s - t_prev); a message updates the sender's velocity (h_v);
  ///     then the MRSE is predicted to s with the last command and updated with the
  ///     information-weighted x^U (h_p of H^f).
  ///  2. MRSE predicted to t with the last command v_d (eq:focal_model); IMU acceleration
  ///     update (h_a).
  ///  3. VIO fusion: lambda_e (eq:lambdat), lambda (eq:lambda), p_F, v_F, a_F (eq:fusion).
  ///  4. Bank predicted to t; goal (goal_L - p_F) or target track (updated at t) - p_F.
  ///  5. Relative states: track minus fused self state.
  ///  6. Without comm: Algorithm 1 (eq:ve) on them -> bank velocity updates (continued
  ///     estimates) -> rebuilt.
  ///  7. Neighbour selection + flocking law (eq:control) -> v_d, heading; acceleration
  ///     limit against the previous command. The limited command is the output and the
  ///     next period's MRSE input. (docs/model/stack.md gives the reasons.)
  void step(const SensorFrameView& frame, const StackOutputView& out);
  StackOutput step(const SensorFrameView& frame);

  int n_worlds() const { return n_worlds_; }
  int n_agents() const { return n_agents_; }
  int threads() const { return threads_; }
  void set_threads(int threads);
  bool comm() const { return comm_; }
  const StackParams& params() const { return params_; }
  double time() const { return t_; }
  /// Number of live tracks summed over all agents (memory grows with this, not N^2).
  std::size_t total_tracks() const;
  /// Bytes held by the stack's state (agents, tracks, scratch, index): linear in agents
  /// plus tracks plus observations of the last frame.
  std::size_t memory_bytes() const;
  /// The neighbour bank of one agent (read-only, for tests and logging).
  const NeighbourBank& bank(int world, int agent) const;
  /// The MRSE focal state [x y vx vy ax ay] of one agent.
  Vec6 mrse_state(int world, int agent) const;
  void reset();

  /// Validate a frame against this stack's shape and clock without stepping.
  void validate(const SensorFrameView& frame) const;

 private:
  int n_worlds_, n_agents_;
  StackParams params_;
  bool comm_;
  int threads_;
  double t_;
  bool started_ = false;
  std::vector<std::unique_ptr<AgentState>> agents_;
  std::vector<std::unique_ptr<StackScratch>> scratch_;  ///< one per worker, grown on demand
  // CSR index of the sparse rows by agent (rebuilt each step, reused memory).
  std::vector<std::size_t> obs_offsets_, obs_order_, comm_offsets_, comm_order_, index_fill_;
  std::vector<std::size_t> repeat_rows_;  ///< scratch of the repeated-message check
};

}  // namespace swarmfly
