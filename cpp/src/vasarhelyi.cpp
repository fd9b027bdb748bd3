// Vásárhelyi et al. 2018 reactive flocking; see cpp/include/swarmfly/vasarhelyi.hpp.
#include "swarmfly/vasarhelyi.hpp"

#include <cmath>
#include <string>
#include <utility>

#include "swarmfly/check.hpp"

namespace swarmfly {

void VasarhelyiParams::validate() const {
  check_nonnegative("v_flock", v_flock);
  check_positive("v_max", v_max);
  check_positive("r0_rep", r0_rep);
  check_nonnegative("p_rep", p_rep);
  check_finite("r0_frict", r0_frict);
  check_nonnegative("C_frict", C_frict);
  check_nonnegative("v_frict", v_frict);
  check_positive("p_frict", p_frict);
  check_positive("a_frict", a_frict);
  // braking_curve squares both: 1e-300 and 1e-200 had underflowed to 0 / 0 (NaN).
  for (const auto& [name, v] :
       {std::pair<const char*, double>{"p_frict", p_frict}, {"a_frict", a_frict}})
    if (!(v >= 1e-150))
      fail(name, "must be >= 1e-150 (the braking curve squares it), got " + fmt(v));
  check_finite("goal_weight", goal_weight);
  check_range("goal_weight", goal_weight, 0.0, 1.0);
  check_nonnegative("d_min", d_min);
  check_positive("d_max", d_max);
  if (!(d_min < d_max))
    fail("d_min", "must be < d_max, got d_min = " + fmt(d_min) + ", d_max = " + fmt(d_max));
  check_positive("interaction_radius", interaction_radius);
  check_finite("fov_deg", fov_deg);
  if (!(fov_deg > 0.0 && fov_deg <= 360.0))
    fail("fov_deg", "must lie in (0, 360], got " + fmt(fov_deg));
  check_nonnegative("blind_margin_deg", blind_margin_deg);
  // As FlockingParams: beyond the inputs' bound the pair terms overflow (v_flock = 1e300 gave
  // a zero command).
  const std::pair<const char*, double> bounded[] = {
      {"v_flock", v_flock}, {"v_max", v_max},       {"r0_rep", r0_rep},
      {"p_rep", p_rep},     {"r0_frict", r0_frict}, {"C_frict", C_frict},
      {"v_frict", v_frict}, {"p_frict", p_frict},   {"a_frict", a_frict},
      {"d_min", d_min},     {"d_max", d_max},       {"interaction_radius", interaction_radius},
  };
  for (const auto& [name, v] : bounded)
    if (!within_magnitude(v))
      fail(name,
           "must be at most 1e150 in magnitude (the law's products would overflow), got " + fmt(v));
  // As FlockingParams' v_D: the command is clipped to v_max, so a faster preferred speed
  // could never be flown.
  if (v_flock > v_max)
    fail("v_flock", "must be <= v_max (" + fmt(v_max) + "): the command is clipped to v_max, got " +
                        fmt(v_flock));
}

double braking_curve(double r, double a, double p) {
  if (r <= 0.0) return 0.0;
  if (r * p < a / p) return r * p;
  return std::sqrt(2.0 * a * r - a * a / (p * p));
}

namespace {
constexpr double kTiny = 1e-9;
}  // namespace

void vasarhelyi_pair_terms(const VasarhelyiParams& prm, const Vec2& p, const Vec2& v, double d,
                           Vec2& v_rep, Vec2& v_frict) {
  if (d < prm.r0_rep) v_rep += prm.p_rep * (prm.r0_rep - d) * (-p / d);
  // Alignment: v_ij = |v_i - v_j| beyond the allowed slack (braking curve of the distance).
  const double v_ij = v.norm();
  const double v_allowed =
      std::max(prm.v_frict, braking_curve(d - prm.r0_frict, prm.a_frict, prm.p_frict));
  if (v_ij > v_allowed) v_frict += prm.C_frict * (v_ij - v_allowed) * v / v_ij;
}

double vasarhelyi_self_propulsion(const VasarhelyiParams& prm, const Vec2& goal_rel,
                                  const Vec2& own_velocity, Vec2& dir) {
  // Speed v_flock scheduled like eq:vg by the goal distance, direction blended between the own
  // velocity (published model) and the goal (goal_weight).
  const double r_t = goal_rel.norm();
  dir = Vec2::Zero();
  const double own = own_velocity.norm();
  if (own > kTiny) dir += (1.0 - prm.goal_weight) * own_velocity / own;
  if (r_t > kTiny) dir += prm.goal_weight * goal_rel / r_t;
  if (dir.norm() <= kTiny) dir = r_t > kTiny ? Vec2(goal_rel / r_t) : Vec2(1.0, 0.0);
  dir.normalize();
  double speed = prm.v_flock;
  if (r_t > kTiny || prm.goal_weight > 0.0) {
    if (r_t <= prm.d_min)
      speed = 0.0;
    else if (r_t <= prm.d_max)
      speed = prm.v_flock * (r_t - prm.d_min) / (prm.d_max - prm.d_min);
  }
  return speed;
}

Vec2 vasarhelyi_limit(const VasarhelyiParams& prm, Vec2 v) {
  clip_speed(v, prm.v_max);  // p_rep * r0_rep = 1e200 had been cut to a zero command
  return v;
}

FlockingOutput vasarhelyi_command(const VasarhelyiParams& prm,
                                  const std::vector<NeighbourEstimate>& obs, const Vec2& goal_rel,
                                  const Vec2& own_velocity, bool goal_is_target) {
  prm.validate();
  return vasarhelyi_command_prevalidated(prm, obs, goal_rel, own_velocity, goal_is_target);
}

FlockingOutput vasarhelyi_command_prevalidated(const VasarhelyiParams& prm,
                                               const std::vector<NeighbourEstimate>& obs,
                                               const Vec2& goal_rel, const Vec2& own_velocity,
                                               bool goal_is_target) {
  // The flocking law's bound (check.hpp): beyond 1e150 a squared norm overflows and the
  // command is NaN or silently zero.
  check_magnitude("goal_rel", goal_rel);
  check_magnitude("own_velocity", own_velocity);
  FlockingOutput out;
  Vec2 v_rep = Vec2::Zero(), v_frict = Vec2::Zero();
  std::vector<double> bearings;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    const auto& o = obs[i];
    if (!within_magnitude(o.p.x()) || !within_magnitude(o.p.y()))
      check_magnitude(("obs[" + std::to_string(i) + "].p").c_str(), o.p);
    if (!within_magnitude(o.v.x()) || !within_magnitude(o.v.y()))
      check_magnitude(("obs[" + std::to_string(i) + "].v").c_str(), o.v);
    const double d = o.p.norm();
    if (d <= kTiny || d > prm.interaction_radius) continue;
    out.selected.push_back(static_cast<int>(i));
    bearings.push_back(std::atan2(o.p.y(), o.p.x()));
    vasarhelyi_pair_terms(prm, o.p, o.v, d, v_rep, v_frict);
  }
  const double r_t = goal_rel.norm();
  if (goal_is_target && r_t > kTiny) {
    // The target is repelled, not aligned with: only the repulsion part of the pair terms.
    if (r_t < prm.r0_rep) v_rep += prm.p_rep * (prm.r0_rep - r_t) * (-goal_rel / r_t);
    if (r_t <= prm.interaction_radius) bearings.push_back(std::atan2(goal_rel.y(), goal_rel.x()));
  }
  Vec2 dir;
  const double speed = vasarhelyi_self_propulsion(prm, goal_rel, own_velocity, dir);
  out.psi = std::atan2(dir.y(), dir.x());
  out.v_g = speed;
  out.r_d = v_rep;
  out.r_d_dot = v_frict;
  const Vec2 v = speed * dir + v_rep + v_frict;
  out.v_d = vasarhelyi_limit(prm, v);
  out.speed_limited = out.v_d != v;
  out.target_in_n = goal_is_target && r_t > kTiny && r_t < prm.r0_rep;
  out.heading = blind_spot_heading(out.psi, bearings, prm.fov_deg, prm.blind_margin_deg);
  return out;
}

}  // namespace swarmfly
