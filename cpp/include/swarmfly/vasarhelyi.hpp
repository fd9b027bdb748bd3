// The reactive flocking baseline of Vásárhelyi et al. 2018 ("Optimized flocking of autonomous
// drones in confined environments", Science Robotics 3(20):eaat3536): repulsion, velocity
// alignment with the braking-curve friction, self-propulsion, plus a goal/target term, behind
// the same interface as flocking_command (same inputs, a FlockingOutput).
//
// Inputs are relative to the focal UAV (neighbour - self) in the axes of L, as in flocking.hpp.
// No wall or obstacle shills.
#pragma once

#include <vector>

#include "swarmfly/flocking.hpp"

namespace swarmfly {

/// Parameters of the baseline. Defaults: the optimised set of the paper (Table 1, optimised for
/// v_flock = 6 m/s); the goal-term parameters are ours (documented in docs/model/controller.md).
struct VasarhelyiParams {
  double v_flock = 6.0;    ///< self-propelled (preferred) speed [m/s]
  double v_max = 8.0;      ///< speed cut-off of the total command [m/s]
  double r0_rep = 25.0;    ///< repulsion range [m]
  double p_rep = 0.13;     ///< repulsion gain [1/s]
  double r0_frict = 85.3;  ///< stopping-point offset of the alignment braking curve [m]
  double C_frict = 0.05;   ///< alignment (friction) coefficient [-]
  double v_frict = 0.63;   ///< velocity slack of alignment [m/s]
  double p_frict = 3.2;    ///< gain of the braking curve [1/s]
  double a_frict = 4.16;   ///< acceleration of the braking curve [m/s^2]
  // --- ours: goal term, interaction range, heading ---
  double goal_weight = 1.0;  ///< 0: propel along own velocity (published); 1: toward the goal
  double d_min = 13.0;       ///< self-propulsion speed 0 within d_min of the goal [m] (eq:vg)
  double d_max = 33.0;       ///< full v_flock beyond d_max; linear in between [m]
  double interaction_radius = 30.0;  ///< agents farther than this are ignored [m]
  double fov_deg = 320.0;            ///< as FlockingParams::fov_deg
  double blind_margin_deg = 5.0;     ///< as FlockingParams::blind_margin_deg

  /// Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

/// The braking curve D(r, a, p) of Vásárhelyi et al. 2018: 0 for r <= 0, r p for
/// 0 < r p < a / p, sqrt(2 a r - a^2 / p^2) otherwise.
double braking_curve(double r, double a, double p);

/// The two pair terms of one interacting agent at relative position p (distance d > 0) and
/// relative velocity v, added to v_rep (repulsion within r0_rep) and v_frict (alignment beyond
/// the braking-curve slack). Shared by vasarhelyi_command and vasarhelyi_rollout.
void vasarhelyi_pair_terms(const VasarhelyiParams& params, const Vec2& p, const Vec2& v, double d,
                           Vec2& v_rep, Vec2& v_frict);

/// Self-propulsion: returns its speed (v_flock scheduled like eq:vg by the goal distance) and
/// sets its unit direction `dir` (own velocity blended with the goal by goal_weight).
double vasarhelyi_self_propulsion(const VasarhelyiParams& params, const Vec2& goal_rel,
                                  const Vec2& own_velocity, Vec2& dir);

/// The speed cut-off v_max of the total command.
Vec2 vasarhelyi_limit(const VasarhelyiParams& params, Vec2 v);

/// Closed-loop rollout of the baseline with perfect sensing (the loop robotsim simulates), for
/// B worlds of N agents: every agent interacts with all others within interaction_radius
/// (found by a uniform grid when N > brute_force_max, so the cost grows with N, not N^2);
/// velocity follows the command with a first-order response (time constant tau), positions
/// integrate the velocity. p, v: B*N*2 row-major, updated in place; goal: B*2 (absolute).
/// p_hist: optional ((steps / record_every) + 1) * B * N * 2 record of positions.
void vasarhelyi_rollout(const VasarhelyiParams& params, int n_worlds, int n_agents, double* p,
                        double* v, const double* goal, int steps, double dt, double tau,
                        double* p_hist = nullptr, int record_every = 1, int brute_force_max = 32);

/// One command of the baseline. own_velocity: the focal UAV's velocity estimate (direction of
/// self-propulsion when goal_weight < 1). goal_is_target: a target UAV is also repelled. The
/// output reuses FlockingOutput: selected = interacting agents, psi = direction of
/// self-propulsion, v_g = its speed, r_d = sum of repulsion terms, r_d_dot = sum of alignment
/// terms, weights/rules empty.
FlockingOutput vasarhelyi_command(const VasarhelyiParams& params,
                                  const std::vector<NeighbourEstimate>& obs, const Vec2& goal_rel,
                                  const Vec2& own_velocity, bool goal_is_target = false);
/// vasarhelyi_command for params the caller has validated (once for a batch of agents):
/// goal_rel, own_velocity and obs are still checked.
FlockingOutput vasarhelyi_command_prevalidated(const VasarhelyiParams& params,
                                               const std::vector<NeighbourEstimate>& obs,
                                               const Vec2& goal_rel, const Vec2& own_velocity,
                                               bool goal_is_target = false);

}  // namespace swarmfly
