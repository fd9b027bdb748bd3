// The paper's high-level flocking controller (eq:control, eq:position_error, eq:weight, eq:vg),
// the neighbour selection N from O, and the heading command that keeps neighbours out of the
// rear blind spot of the mutual-perception sensor (contract C1 of the project).
//
// Everything here is a pure function of its arguments (no hidden state), so that Algorithm 1
// (velocity estimation) can re-run the law from another UAV's point of view.
//
// Conventions: 2-D, SI units, axes of the focal UAV's frame L (ENU, parallel for all UAVs).
// Every input is RELATIVE to the focal UAV: neighbour minus self (position, velocity). A
// bearing phi is atan2(y, x) of a relative position, in (-pi, pi].
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <vector>

#include "swarmfly/kalman.hpp"

namespace swarmfly {

/// One observable UAV (an element of O), relative to the focal UAV, in the axes of L.
struct NeighbourEstimate {
  std::int64_t id = 0;
  Vec2 p = Vec2::Zero();      ///< relative position (neighbour - self) [m]
  Vec2 v = Vec2::Zero();      ///< relative velocity (neighbour - self) [m/s]
  Mat2 p_cov = Mat2::Zero();  ///< covariance of p [m^2] (symmetric, PSD; zero = exact)
};

/// The form of the weight w(phi_i, Psi) of eq:position_error. Every form gives a raw weight
/// that falls strictly with theta = |wrap(phi - Psi)| in [0, pi]; the raw weights are then
/// normalised to sum to 1, which is eq:weight.
enum class WeightForm : int {
  VonMises = 0,  ///< raw = exp(kappa * (cos(theta) - 1))   (default, smooth in phi)
  Linear = 1,    ///< raw = 1 - (1 - rear_ratio) * theta / pi  (piecewise-linear alternative)
};

/// A user-supplied raw weight as a function of theta in [0, pi] (C++ only). It must be
/// positive and strictly decreasing on [0, pi]; it is normalised like the built-in forms.
using WeightFunction = std::function<double(double theta)>;

/// Every parameter of the flocking law, with the defaults documented in docs/model.md.
struct FlockingParams {
  // --- formation and group velocity (eq:control, eq:vg) ---
  double d_des = 13.0;  ///< desired distance to a neighbour / triangle leg [m] (paper: 13 m)
  double v_D = 5.0;     ///< desired maximal group speed of eq:vg [m/s] (paper: 5 m/s), <= v_max
  double kp = 0.4;      ///< position gain of eq:control [1/s]
  double kv = 0.5;      ///< velocity gain of eq:control [-]
  double d_min = 13.0;  ///< eq:vg: v_G = 0 within d_min of the goal/target [m]
  double d_max = 33.0;  ///< eq:vg: v_G = v_D beyond d_max [m]
  // --- neighbour selection N from O ---
  int k_neighbours = 6;             ///< the k nearest candidates form N (more on a distance tie)
  double perception_radius = 30.0;  ///< candidates farther than this are ignored [m]
  double min_angular_separation_deg = 15.0;  ///< a farther candidate closer in bearing is dropped
  double max_position_sigma = 4.0;  ///< tracks with sqrt(max eig p_cov) above this are ignored [m]
  bool gabriel = true;              ///< drop j when another candidate lies in the disc on 0..p_j
  // --- geometric rules g ---
  double triangle_angle_deg =
      90.0;  ///< triangle with a bearing-adjacent neighbour up to this angle
  // --- weights w ---
  WeightForm weight_form = WeightForm::VonMises;
  double weight_kappa = 1.0;       ///< concentration of the VonMises form [-]
  double weight_rear_ratio = 0.2;  ///< raw weight at theta = pi of the Linear form, in (0, 1)
  WeightFunction weight_function;  ///< if set, replaces weight_form (C++ only)
  // --- emergency separation (not in the paper; inactive in normal formation flight) ---
  double safety_distance = 6.5;  ///< tracked UAVs closer than this push the UAV away [m]; 0 = off
  double safety_gain = 1.0;      ///< push = safety_gain * (safety_distance - d) [1/s]
  // --- command limits ---
  double v_max = 8.0;  ///< speed limit applied to v_d [m/s]
  double a_max = 3.0;  ///< acceleration limit used by limit_acceleration [m/s^2]
  // --- heading ---
  double fov_deg = 320.0;         ///< horizontal FOV of mutual perception; blind spot = 360 - fov
  double blind_margin_deg = 5.0;  ///< extra clearance kept on each side of the blind spot [deg]
  double heading_radius = 30.0;   ///< tracks within this distance are kept out of the blind spot

  /// Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

/// Which geometric rule g produced a neighbour's contribution.
enum class Rule : int {
  Distance = 0,  ///< keep d_des to the single neighbour
  Triangle = 1,  ///< apex of the triangle with a bearing-adjacent neighbour (legs d_des)
  Target = 2,    ///< the target inside d_min: keep d_min from it
};

struct FlockingOutput {
  Vec2 v_d = Vec2::Zero();      ///< desired velocity of eq:control, speed-limited [m/s]
  double heading = 0.0;         ///< heading command [rad], keeps neighbours out of the blind spot
  std::vector<int> selected;    ///< N as indices into the input obs, in increasing distance
  double psi = 0.0;             ///< group heading Psi [rad]
  Vec2 r_d = Vec2::Zero();      ///< eq:position_error: desired position relative to self [m]
  Vec2 r_d_dot = Vec2::Zero();  ///< time derivative of r_d from the relative velocities [m/s]
  std::vector<double> weights;  ///< w of each selected neighbour (aligned with `selected`)
  std::vector<int> rules;       ///< Rule of each selected neighbour (aligned with `selected`)
  double target_weight = 0.0;   ///< w of the target when it joined N (else 0)
  double v_g = 0.0;             ///< |v_G| of eq:vg [m/s]
  bool target_in_n = false;     ///< the target joined N (goal_is_target and inside d_min)
  bool speed_limited = false;   ///< the speed limit v_max was active
  bool safety_active = false;   ///< a UAV closer than safety_distance added a push
};

/// Scratch buffers of the unchecked entries below, reused between calls: once their capacity
/// has grown to the largest scene seen, a call allocates nothing. One per thread (not shared).
/// The geometry (dist, u, phi, trusted) has one entry per obs entry. The selection's and the
/// law's buffers only grow (their size is that of the largest scene seen, not the current
/// one's), each group together behind one size test: do not resize them from outside.
struct FlockingWorkspace {
  // --- geometry of obs (flocking_geometry, or the caller with kFlockingGeometryGiven) ---
  std::vector<double> dist;            ///< |p| of each obs entry
  std::vector<Vec2> u;                 ///< p / |p| (the bearing as a unit vector; 0 if |p| tiny)
  std::vector<double> phi;             ///< atan2 bearing of each obs entry once needed, else NaN
  std::vector<unsigned char> trusted;  ///< sqrt(max eig p_cov) <= max_position_sigma
  // --- the selection's group (sized by obs) ---
  std::vector<int> cand;       ///< the candidates in distance order, then N over its start
  std::vector<double> cand_d;  ///< their distances
  std::vector<Vec2> sorted_p;  ///< their positions
  std::vector<Vec2> sel_u;     ///< unit bearings of the members of N taken so far
  // --- the law's group (sized by N; w one more, for the target) ---
  std::vector<double> w;    ///< raw weights of N (+ target), normalised unless CommandOnly
  std::vector<Vec2> un;     ///< unit bearings of N, contiguous
  std::vector<int> order;   ///< bearing order of N
  std::vector<double> key;  ///< pseudo-angle of each member of N (monotone in bearing)
  std::vector<Vec2> g_sum, g_dot_sum;  ///< per member of N: sum of its triangle apexes
  std::vector<int> used;               ///< per member of N: number of its triangles
  // --- the blind-spot heading search ---
  std::vector<double> bearings, hcands;  ///< bearings and candidate headings
  std::vector<double> rear;
  /// Cosines derived from the params (the angular thresholds as dot-product bounds), cached
  /// for the params values in `cached_deg` (recomputed when any of them changes).
  double cached_deg[4] = {-1.0, -1.0, -1.0, -1.0};
  double cos_sep = 1.0, cos_tri = 1.0, cos_clear = 1.0;
  bool clear_usable = false;  ///< half blind spot + 1e-6 <= pi: the dot-product test applies
};

/// Wrap an angle to (-pi, pi].
double wrap_angle(double a);

/// |v_G| of eq:vg for a distance r to the goal/target.
double group_speed(const FlockingParams& params, double r);

/// Normalised weights of eq:weight for bearings phi and group heading psi (sum 1; strictly
/// decreasing in theta = |wrap(phi - psi)|). Empty input gives an empty output.
std::vector<double> neighbour_weights(const FlockingParams& params, const std::vector<double>& phi,
                                      double psi);

/// Neighbour selection N from O (also Algorithm 1's get_nbhd): indices into `obs`, sorted by
/// increasing distance. Rule: drop tracks with position sigma > max_position_sigma, farther than
/// perception_radius, or at (numerically) zero distance; with `gabriel`, drop j when another
/// candidate k lies strictly inside the disc whose diameter is the segment self..p_j (k is
/// "between"); walk the rest by increasing distance, skipping any candidate within
/// min_angular_separation of one already taken, until k_neighbours are taken. Candidates at
/// equal distance (relative 1e-9) are judged together against the nearer ones only and taken
/// together, so N never depends on the order of `obs` (and may exceed k on such a tie).
std::vector<int> select_neighbours(const FlockingParams& params,
                                   const std::vector<NeighbourEstimate>& obs);

/// eq:control with eq:position_error, eq:weight and eq:vg. `obs` is the surroundings O (every
/// tracked UAV, relative to the focal one); N is selected from it inside, with
/// select_neighbours, and reported in `selected`. goal_rel = goal (or target) minus self.
/// goal_is_target: the goal is a (moving) target UAV that joins N inside d_min, and the command
/// then never has a component toward it. Any tracked UAV closer than safety_distance adds
/// safety_gain * (safety_distance - d) away from it (after eq:control, before the target rule and
/// the speed limit). The speed limit v_max is applied; the acceleration limit is NOT (see
/// limit_acceleration).
FlockingOutput flocking_command(const FlockingParams& params,
                                const std::vector<NeighbourEstimate>& obs, const Vec2& goal_rel,
                                bool goal_is_target);
/// flocking_command for params the caller has validated (params.validate() once for a batch
/// of agents, not once per agent): goal_rel and obs are still checked.
FlockingOutput flocking_command_prevalidated(const FlockingParams& params,
                                             const std::vector<NeighbourEstimate>& obs,
                                             const Vec2& goal_rel, bool goal_is_target);

/// The speed limit of a command: v scaled to length v_max when it is longer (true then). A v
/// whose squared norm overflows (a product of two parameters within their 1e150 bounds, such as
/// kp * d_des = 1e200) is measured after dividing by its larger component: its norm had been
/// inf, and v scaled by v_max / inf to a zero command. The components themselves stay finite
/// (every term of the laws is a product of two bounded values with a unit vector). NaN is
/// left as it is (false).
inline bool clip_speed(Vec2& v, double v_max) {
  const double speed = v.norm();
  if (!(speed > v_max)) return false;
  if (speed <= std::numeric_limits<double>::max()) {
    v *= v_max / speed;
  } else {
    const Vec2 u = v / v.cwiseAbs().maxCoeff();
    v = u * (v_max / u.norm());
  }
  return true;
}

/// Acceleration limit as a separate step: v_prev + clamp(v_new - v_prev, |.| <= a_max * dt).
Vec2 limit_acceleration(const FlockingParams& params, const Vec2& v_prev, const Vec2& v_new,
                        double dt);

/// Heading closest to `preferred` that keeps every bearing at least half the blind spot
/// (360 - fov_deg)/2 + margin_deg away from the direction behind the UAV; when no heading
/// does, the one that maximises the smallest such clearance. All angles in radians except the
/// two in degrees.
double blind_spot_heading(double preferred, const std::vector<double>& bearings, double fov_deg,
                          double margin_deg);

// --- Unchecked fast entries --------------------------------------------------------------
// The same core as the checked functions above (which run it on a per-thread workspace),
// without validating params or inputs and without heap allocation once `ws` and the outputs
// have grown. Angular tests are dot products of unit bearing vectors against precomputed
// cosines (see docs/model/controller.md, "Fast path"): the continuous outputs equal those of
// the angle arithmetic to ~1e-15, the discrete ones (N, rules, target_in_n) are the same
// except within ~1e-12 rad of a threshold. Preconditions:
// params.validate() passed (once, by whoever holds the params), every obs entry finite with a
// symmetric PSD p_cov (as check_obs of the checked entries), goal_rel finite. Used by the
// onboard stack and by Algorithm 1 (VelocityEstimator), which validate their params once at
// construction; Python reaches the checked entries only.

/// select_neighbours into `sel` (cleared first). geometry_given: ws.dist, ws.u and ws.trusted
/// already hold obs' geometry as flocking_geometry fills it (ws.phi is not read here).
void select_neighbours_unchecked(const FlockingParams& params,
                                 const std::vector<NeighbourEstimate>& obs, FlockingWorkspace& ws,
                                 std::vector<int>& sel, bool geometry_given = false);

/// A surroundings O held as plain arrays with its geometry, for a caller that has them so
/// (Algorithm 1's table of relative states, which needs no NeighbourEstimate per view): entry
/// j is at p[j] (relative position), v[j] (relative velocity), with dist[j] = |p[j]|, u[j] and
/// trusted[j] exactly as flocking_geometry computes them from that entry (u zero when
/// dist <= 1e-9; trusted from its p_cov). v is read by the law only.
struct FlockingObsArrays {
  std::size_t size = 0;
  const Vec2* p = nullptr;
  const Vec2* v = nullptr;
  const double* dist = nullptr;
  const Vec2* u = nullptr;
  const unsigned char* trusted = nullptr;
};

/// select_neighbours_unchecked on arrays (their geometry given): the same N, bit for bit, as
/// on the NeighbourEstimate list of the same entries.
void select_neighbours_unchecked(const FlockingParams& params, const FlockingObsArrays& obs,
                                 FlockingWorkspace& ws, std::vector<int>& sel);

/// Options of flocking_command_unchecked (bit flags).
enum FlockingFlags : unsigned {
  /// ws.dist, ws.u, ws.trusted and ws.phi already hold obs' geometry as flocking_geometry fills
  /// it (phi: NaN, or the bearing; e.g. copied from a selection over a superset of obs, as
  /// Algorithm 1 does): no norm, covariance eigenvalue or bearing of obs is evaluated twice.
  /// ws.phi is read (and must then be sized) only when the heading is computed.
  kFlockingGeometryGiven = 1u,
  /// Skip the heading (Algorithm 1 needs v_d only): neither Psi's angle nor the blind-spot
  /// heading is computed, out.psi and out.heading are NaN (every other field as without it).
  kFlockingNoHeading = 2u,
  /// out.selected already holds N as indices into obs, exactly as the selection would return
  /// it (the caller proved it, as Algorithm 1 does for its N^i, with or without the focal
  /// UAV): the selection is not re-run.
  kFlockingSelectionGiven = 4u,
  /// Only v_d and N are needed (Algorithm 1): out.weights and out.rules are not written (left
  /// as they were); every other field as without it, bit for bit.
  kFlockingCommandOnly = 8u,
};

/// The selection's tie rule: distances lo <= hi are judged as one group (taken together,
/// tested against the nearer neighbours only) when hi - lo <= 1e-9 max(1, lo).
inline bool distances_tie(double lo, double hi) {
  return hi - lo <= 1e-9 * std::max(1.0, lo);
}

/// flocking_command into `out` (every field overwritten), see FlockingFlags.
void flocking_command_unchecked(const FlockingParams& params,
                                const std::vector<NeighbourEstimate>& obs, const Vec2& goal_rel,
                                bool goal_is_target, FlockingWorkspace& ws, FlockingOutput& out,
                                unsigned flags = 0u);

/// flocking_command_unchecked on arrays: the geometry is the arrays' (kFlockingGeometryGiven is
/// implied; the bearings of a heading search are computed where needed, ws.phi is not used).
/// The same output, bit for bit, as on the NeighbourEstimate list of the same entries.
void flocking_command_unchecked(const FlockingParams& params, const FlockingObsArrays& obs,
                                const Vec2& goal_rel, bool goal_is_target, FlockingWorkspace& ws,
                                FlockingOutput& out, unsigned flags = 0u);

/// limit_acceleration without its checks (finite velocities, dt >= 0, validated params).
/// Inline: Algorithm 1 applies it once per oUAV and period.
inline Vec2 limit_acceleration_unchecked(const FlockingParams& params, const Vec2& v_prev,
                                         const Vec2& v_new, double dt) {
  const Vec2 dv = v_new - v_prev;
  const double lim = params.a_max * dt;
  const double n = dv.norm();
  if (n <= lim) return v_new;
  return v_prev + dv * (lim / n);
}

/// Fill ws.dist (|p|), ws.u (p / |p|, zero when |p| <= 1e-9), ws.trusted (position sigma <=
/// max_position_sigma) and ws.phi (NaN: the angles are computed on demand) for obs.
void flocking_geometry(const FlockingParams& params, const std::vector<NeighbourEstimate>& obs,
                       FlockingWorkspace& ws);

}  // namespace swarmfly
