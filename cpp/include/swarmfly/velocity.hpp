// Communication-less velocity estimation of observable UAVs: the paper's Algorithm 1 with
// the first-order model eq:ve.
//
// For each oUAV i of the focal UAV f (all vectors in the axes of f's frame L):
//   get_nbhd:  the controller's select_neighbours, applied from i's estimated position over
//              f's surroundings model O^f without i (every entry re-expressed relative to i);
//   tf_to_nb:  a translation by -p_i (frames are parallel): f's own position [0 0] becomes
//              -p_i, the goal/target relative position r^f_t becomes r^f_t - p_i;
//   if i is in f's own neighbourhood N^f, f joins N^i;
//   v_d^i = flocking_command(N^i, r^i_t) (the same control law: homogeneity assumption);
//   v_e^i(k+1) = q1 v_e^i(k) + q2 v_d^i(k+1)  (eq:ve), one state per oUAV kept between steps;
//              v_d^i(k+1), the command in force during (k, k+1], is the one estimated at
//              step k, so the output at step k+1 is i's velocity at that step's time.
// Only f's own estimates enter (its neighbour bank, its own velocity, its goal): no other
// UAV's true state.
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include "swarmfly/flocking.hpp"
#include "swarmfly/kalman.hpp"

namespace swarmfly {

/// How f enters the estimated neighbourhood N^i of an oUAV i.
enum class FocalRule : int {
  /// The paper's Algorithm 1: N^i = select_neighbours(O^f \ {i} seen from i), then f is
  /// appended iff i is in N^f (mutual neighbourhood assumed).
  Paper = 0,
  /// f is one more candidate of i's selection: N^i = select_neighbours((O^f \ {i}) u {f}
  /// seen from i). Exact whenever i's surroundings are contained in O^f u {f}.
  Candidate = 1,
};

/// Smallest model_sigma [m/s]: eq:ve's covariance settles at (q2 / (1 - q1))^2 model_sigma^2
/// (the fully correlated recursion of step_unchecked; model_sigma^2 at a DC gain of 1), so
/// that R stays a normal, positive definite matrix.
constexpr double kModelSigmaMin = 1e-9;

struct VelocityEstimatorParams {
  /// The swarm's control law, assumed identical on every UAV (homogeneity).
  FlockingParams flocking;
  /// eq:ve parameters, identified at the period dt_model (fit_first_order). Defaults:
  /// exp(-dt/tau) and 1 - exp(-dt/tau) of the simulator's first-order response (tau = 0.5 s,
  /// dt = 0.1 s), confirmed by experiments/identify_velocity_model.py (docs/model/velocity.md).
  double q1 = 0.8187;
  double q2 = 0.1813;
  /// Sampling period at which q1, q2 hold [s]. A step of another length dt uses the same
  /// continuous model: q1' = q1^(dt/dt_model), q2' = g (1 - q1'), g = q2 / (1 - q1).
  double dt_model = 0.1;
  FocalRule focal_rule = FocalRule::Paper;
  /// Apply the controller's limit_acceleration to v_d^i (as every UAV's stack does to its
  /// own command), keeping the previous v_d^i per oUAV; a restarted one is limited from the
  /// bank's velocity, held to v_max, over the time since the first step plus dt_model
  /// (docs/model.md).
  bool limit_acceleration = true;
  /// Standard deviation per axis of the error of the homogeneity assumption itself (hidden
  /// neighbours of i, its own estimation errors) [m/s], >= kModelSigmaMin; added to the
  /// covariance of v_d^i.
  double model_sigma = 0.3;
  /// Propagate the oUAVs' position covariances through the control law (first-order
  /// divided differences, 4 extra control-law evaluations per involved UAV). Off: the
  /// covariance of v_d^i is model_sigma^2 I only. Off by default: it costs about 7x the
  /// estimator's time and left the flagship's metrics unchanged (docs/model.md).
  bool spread_covariance = false;
  /// A new oUAV starts eq:ve from the bank's velocity estimate (v_rel + v_self) with this
  /// standard deviation per axis [m/s] unless a velocity covariance is given.
  double initial_sigma = 1.0;
  /// An oUAV absent for longer than this [s] (or a gap between steps longer than this)
  /// restarts eq:ve from the bank's estimate.
  double max_gap = 0.5;
  /// The id f uses for itself inside N^i (must not collide with the oUAVs' ids).
  std::int64_t self_id = -1;

  /// Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

/// One estimated velocity, ready for NeighbourBank::update_velocity (h_v = 1) unless restarted.
struct VelocityMeasurement {
  std::int64_t id;
  Vec2 v;               ///< estimated velocity of the oUAV at t, in L (absolute) [m/s]
  Mat2 R;               ///< its covariance
  Vec2 v_d;             ///< v_d^i estimated now (absolute, after the limits): i's command from t on
  int n_neighbourhood;  ///< |N^i| used (including f when it was added)
  bool focal_added;     ///< f was in N^i
  bool restarted;       ///< eq:ve (re)started this step from the bank's estimate
};

/// Algorithm 1 of one focal UAV, with the eq:ve state of every oUAV between steps.
class VelocityEstimator {
 public:
  explicit VelocityEstimator(const VelocityEstimatorParams& params = {});

  /// One control period ending at time t.
  /// obs: f's surroundings O^f, RELATIVE to f (in the stack: the tracks before this step's
  ///      velocity updates, which the controller then sees; ids unique and != self_id);
  ///      v_self: f's own estimated velocity in L;
  /// goal_rel: goal or target minus f's position; goal_is_target as for flocking_command;
  /// v_cov: optional velocity covariance per obs entry (same order), else initial_sigma.
  /// Returns one measurement per obs entry, in the order of obs.
  std::vector<VelocityMeasurement> step(double t, const std::vector<NeighbourEstimate>& obs,
                                        const Vec2& v_self, const Vec2& goal_rel,
                                        bool goal_is_target,
                                        const std::vector<Mat2>* v_cov = nullptr);

  /// step() without check_inputs, into a buffer of the estimator (valid until the next step or
  /// reset; no heap allocation once grown). For a caller whose inputs satisfy check_inputs by
  /// construction (the onboard stack: obs built from its bank, ids unique and != self_id, p_cov
  /// and v_cov covariances of Kalman tracks, t nondecreasing); the results are then those of
  /// step(). Other inputs are undefined behaviour (no throw).
  const std::vector<VelocityMeasurement>& step_unchecked(double t,
                                                         const std::vector<NeighbourEstimate>& obs,
                                                         const Vec2& v_self, const Vec2& goal_rel,
                                                         bool goal_is_target,
                                                         const std::vector<Mat2>* v_cov = nullptr);

  /// The control-law part of Algorithm 1 for one oUAV (index i into obs), without eq:ve,
  /// without the acceleration limit and without state: v_d^i in L (absolute). `focal_added`
  /// and `n_neighbourhood` are reported through the pointers when given.
  static Vec2 desired_velocity(const VelocityEstimatorParams& params,
                               const std::vector<NeighbourEstimate>& obs,
                               const std::vector<int>& focal_neighbourhood, std::size_t i,
                               const Vec2& v_self, const Vec2& goal_rel, bool goal_is_target,
                               bool* focal_added = nullptr, int* n_neighbourhood = nullptr);

  /// The estimated neighbourhood N^i (get_nbhd + tf_to_nb), relative to i, in the order
  /// flocking_command receives it; f (when added) has id self_id.
  static std::vector<NeighbourEstimate> neighbourhood_of(
      const VelocityEstimatorParams& params, const std::vector<NeighbourEstimate>& obs,
      const std::vector<int>& focal_neighbourhood, std::size_t i, const Vec2& v_self);

  /// The checks step() makes before changing any state (throws std::invalid_argument).
  void check_inputs(double t, const std::vector<NeighbourEstimate>& obs, const Vec2& v_self,
                    const Vec2& goal_rel, const std::vector<Mat2>* v_cov) const;

  const VelocityEstimatorParams& params() const { return params_; }
  /// ids with eq:ve state.
  std::vector<std::int64_t> ids() const;
  std::size_t size() const { return states_.size(); }
  void reset();

 private:
  struct State {
    /// Every field is set where a State is made (step_unchecked writes one in place): no
    /// zero-initialisation by emplace_back.
    State() {}  // NOLINT(modernize-use-equals-default): = default would value-initialise
    std::int64_t id;
    double t;  ///< stamp of v_e
    Vec2 v_e;  ///< eq:ve state (absolute, L)
    Mat2 P;    ///< its covariance
    Vec2 v_d;  ///< last v_d^i: the command i applies until the next step
    Mat2 Pd;   ///< its covariance
  };
  /// Scratch reused between steps (no heap allocation once grown): the selections and the
  /// control law run unchecked on params_, validated once by the constructor.
  struct Scratch {
    FlockingWorkspace focal_ws;  ///< N^f of the focal UAV
    FlockingWorkspace sel_ws;    ///< get_nbhd of an oUAV (geometry: the pair table's)
    FlockingWorkspace law_ws;    ///< the control law from the oUAV's point of view
    std::vector<int> nf, sel;
    std::vector<NeighbourEstimate> nb, pert;  ///< N^i and its perturbation (spread_covariance)
    FlockingOutput fo, fo_pert;
    std::vector<State> next;
    std::vector<VelocityMeasurement> out;  ///< step_unchecked's results
    /// pair_geometry, for the n entries of obs: row i (n + 1 entries from i * (n + 1)) is O^f
    /// seen from obs[i] as the selection reads it: entry j is p_j - p_i, v_j - v_i,
    /// |p_j - p_i| and its unit vector (zero when |p_j - p_i| <= 1e-9; on the diagonal j = i
    /// the distance is 0, so the selection's distance filter drops it before reading anything
    /// else of it, and nothing else is written there), entry n is f itself seen from
    /// i (-p_i, -v_i, |p_i|, -(p_i / |p_i|)). trow: the trust flags of a row (obs', then f's:
    /// those of i, whose p_cov f carries; entry n set per row).
    std::vector<Vec2> pair_p, pair_v, pair_u;
    std::vector<double> pair_d;
    std::vector<unsigned char> trow;
    /// N^i gathered from its row (f appended under the paper's rule) as the law reads it:
    /// positions, velocities, distances, unit bearings, trust flags (entry k from column
    /// sel[k] of the row, an added f from column n); nb_focal is f's index in it, or -1.
    std::vector<Vec2> nb_p, nb_v, nb_u;
    std::vector<double> nb_d;
    std::vector<unsigned char> nb_t;
    int nb_focal = -1;
    /// Whether the law's selection (fo.selected) holds f, when law_of knows it without a scan
    /// (1 / 0; -1: the law re-ran the selection, scan fo.selected for nb_focal).
    int focal_sel = -1;
    std::vector<int> resel;  ///< reselect_with_focal's selection as it is built (grow-only)
  };
  /// Fill the pair table of scratch_ for obs (after N^f's selection, before law_of).
  void pair_geometry(const std::vector<NeighbourEstimate>& obs);
  /// v_d^i (unlimited) from i's point of view, through the scratch: N^i in scratch_.nb_*
  /// (and, with spread_covariance, as NeighbourEstimates in scratch_.nb), the law's output in
  /// scratch_.fo.
  void law_of(const std::vector<NeighbourEstimate>& obs, std::size_t i, const Vec2& goal_i,
              bool goal_is_target);
  /// After law_of's N^i (m entries in scratch_.nb_*, f appended as entry m): the law's own
  /// selection on it into scratch_.fo.selected, without re-running it; false (nothing
  /// derived) when two of the distances tie, the case the selection treats in groups.
  bool reselect_with_focal(std::size_t m);
  /// The eq:ve coefficients (q1', q2') for a step of length dt > 0 (see dt_model).
  void coefficients(double dt, double& a, double& b);

  VelocityEstimatorParams params_;
  double time_;
  /// The time of the first step since construction or reset(): f's start, which the
  /// restart's acceleration limit takes for the swarm's (see step_unchecked).
  double t_start_;
  std::vector<State> states_;  ///< sorted by id
  /// The eq:ve coefficients of the last step length other than dt_model (pow is not re-run
  /// while the step length repeats bit for bit).
  double coef_dt_ = std::numeric_limits<double>::quiet_NaN(), coef_a_ = 1.0, coef_b_ = 0.0;
  Scratch scratch_;
};

/// Algorithm 1 for many focal UAVs at once (one VelocityEstimator each), structure of arrays.
/// Rows of the observation arrays belong to agents by `agent` (any order); outputs are
/// aligned with the input rows. Every agent is stepped, also those without rows (their
/// absent oUAVs age out).
class VelocityEstimatorBatch {
 public:
  VelocityEstimatorBatch(const VelocityEstimatorParams& params, std::size_t n_agents);

  /// m rows: agent[m] in [0, n_agents), id[m], p[m x 2], v[m x 2], p_cov[m x 2 x 2],
  /// v_cov[m x 2 x 2] or nullptr; per agent: v_self[n x 2], goal_rel[n x 2],
  /// goal_is_target[n]. Outputs (resized): v[m x 2], R[m x 2 x 2], v_d[m x 2],
  /// n_neighbourhood[m], flags[m] (bit 0 focal_added, bit 1 restarted). All row-major.
  void step(double t, std::size_t m, const std::int64_t* agent, const std::int64_t* id,
            const double* p, const double* v, const double* p_cov, const double* v_cov,
            const double* v_self, const double* goal_rel, const std::uint8_t* goal_is_target,
            std::vector<double>& v_out, std::vector<double>& R_out, std::vector<double>& vd_out,
            std::vector<std::int32_t>& n_out, std::vector<std::uint8_t>& flags_out);

  std::size_t n_agents() const { return agents_.size(); }
  const VelocityEstimator& agent(std::size_t a) const { return agents_.at(a); }
  void reset();

 private:
  std::vector<VelocityEstimator> agents_;
};

}  // namespace swarmfly
