// Vásárhelyi et al. 2018 reactive flocking; see cpp/include/swarmfly/vasarhelyi.hpp.
#include "swarmfly/vasarhelyi.hpp"

#include <cmath>
#include <string>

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
}

double braking_curve(double r, double a, double p) {
  if (r <= 0.0) return 0.0;
  if (r * p < a / p) return r * p;
  return std::sqrt(2.0 * a * r - a * a / (p * p));
}

FlockingOutput vasarhelyi_command(const VasarhelyiParams& prm,
                                  const std::vector<NeighbourEstimate>& obs, const Vec2& goal_rel,
                                  const Vec2& own_velocity, bool goal_is_target) {
  prm.validate();
  check_finite("goal_rel", goal_rel);
  check_finite("own_velocity", own_velocity);
  constexpr double tiny = 1e-9;
  FlockingOutput out;
  Vec2 v_rep = Vec2::Zero(), v_frict = Vec2::Zero();
  std::vector<double> bearings;
  auto repel = [&](const Vec2& p) {
    const double d = p.norm();
    if (d < prm.r0_rep) v_rep += prm.p_rep * (prm.r0_rep - d) * (-p / d);
  };
  for (std::size_t i = 0; i < obs.size(); ++i) {
    const auto& o = obs[i];
    if (!o.p.allFinite()) fail("obs[" + std::to_string(i) + "].p", "must be finite");
    if (!o.v.allFinite()) fail("obs[" + std::to_string(i) + "].v", "must be finite");
    const double d = o.p.norm();
    if (d <= tiny || d > prm.interaction_radius) continue;
    out.selected.push_back(static_cast<int>(i));
    bearings.push_back(std::atan2(o.p.y(), o.p.x()));
    repel(o.p);
    // Alignment: v_ij = |v_i - v_j| beyond the allowed slack (braking curve of the distance).
    const double v_ij = o.v.norm();
    const double v_allowed =
        std::max(prm.v_frict, braking_curve(d - prm.r0_frict, prm.a_frict, prm.p_frict));
    if (v_ij > v_allowed) v_frict += prm.C_frict * (v_ij - v_allowed) * o.v / v_ij;
  }
  const double r_t = goal_rel.norm();
  if (goal_is_target && r_t > tiny) {
    repel(goal_rel);
    if (r_t <= prm.interaction_radius) bearings.push_back(std::atan2(goal_rel.y(), goal_rel.x()));
  }
  // Self-propulsion: speed v_flock scheduled like eq:vg by the goal distance, direction blended
  // between the own velocity (published model) and the goal (goal_weight).
  Vec2 dir = Vec2::Zero();
  const double own = own_velocity.norm();
  if (own > tiny) dir += (1.0 - prm.goal_weight) * own_velocity / own;
  if (r_t > tiny) dir += prm.goal_weight * goal_rel / r_t;
  if (dir.norm() <= tiny) dir = r_t > tiny ? Vec2(goal_rel / r_t) : Vec2(1.0, 0.0);
  dir.normalize();
  double speed = prm.v_flock;
  if (r_t > tiny || prm.goal_weight > 0.0) {
    if (r_t <= prm.d_min)
      speed = 0.0;
    else if (r_t <= prm.d_max)
      speed = prm.v_flock * (r_t - prm.d_min) / (prm.d_max - prm.d_min);
  }
  out.psi = std::atan2(dir.y(), dir.x());
  out.v_g = speed;
  out.r_d = v_rep;
  out.r_d_dot = v_frict;
  Vec2 v = speed * dir + v_rep + v_frict;
  const double n = v.norm();
  if (n > prm.v_max) {
    v *= prm.v_max / n;
    out.speed_limited = true;
  }
  out.v_d = v;
  out.target_in_n = goal_is_target && r_t > tiny && r_t < prm.r0_rep;
  out.heading = blind_spot_heading(out.psi, bearings, prm.fov_deg, prm.blind_margin_deg);
  return out;
}

}  // namespace swarmfly
