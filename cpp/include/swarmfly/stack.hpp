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
#if __has_include("swarmfly/velocity.hpp")
#define SWARMFLY_STACK_HAS_VELEST 1
#include "swarmfly/velocity.hpp"
#else
#define SWARMFLY_STACK_HAS_VELEST 0
#endif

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
#if SWARMFLY_STACK_HAS_VELEST
  /// Algorithm 1 (eq:ve). Its `flocking` member is ignored: the estimator assumes the
  /// swarm runs this stack's own law (homogeneity), so `flocking` above is used.
  VelocityEstimatorParams velocity;
  /// `velocity` with `flocking` copied in: what every agent's estimator gets.
  VelocityEstimatorParams velocity_params() const {
    VelocityEstimatorParams v = velocity;
    v.flocking = flocking;
    return v;
  }
#endif
  /// Without communication: run Algorithm 1 and feed its estimates to the bank as
  /// velocity measurements. False: no velocity measurements at all without comm.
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
  const double* obs_t = nullptr;               ///< (M,) stamps, <= t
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
  const double* comm_t = nullptr;               ///< (K,)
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
  ///  1. MRSE predict to t with the last commanded velocity v_d (eq:focal_model).
  ///  2. MRSE acceleration update with the IMU sample (H^f, h_a = 1).
  ///  3. For each UVDAR row of the agent, in stamp order: the bank track is predicted to
  ///     the stamp; its prior position minus z gives a self-position sample x^U; then the
  ///     track is updated with z transformed into L by the self position at the stamp
  ///     (fused position of the previous period advanced by the MRSE velocity).
  ///  4. The samples x^U, combined by inverse covariance, update the MRSE position (h_p).
  ///  5. VIO fusion: lambda (eq:lambdat, eq:lambda), then p_F, v_F, a_F (eq:fusion).
  ///  6. Bank predicted to t. Velocity measurements: with comm, the messages; without,
  ///     the Algorithm 1 estimates (eq:ve) from the relative states of step 7's kind.
  ///  7. Relative states (track minus fused self state) -> neighbour selection and
  ///     flocking controller (eq:control) -> v_d, heading.
  ///  8. Acceleration limit against the previous command.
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
  // CSR index of the sparse rows by agent (rebuilt each step, reused memory).
  std::vector<std::size_t> obs_offsets_, obs_order_, comm_offsets_, comm_order_;
};

}  // namespace swarmfly
