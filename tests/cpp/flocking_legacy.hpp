// The flocking law and Algorithm 1's get_nbhd as they were before the fast paths (a verbatim
// copy of cpp/src/flocking.cpp at commit be307f7, made header-only, and of velocity.cpp's
// neighbourhood_of): the reference that test_flocking_fast.cpp holds the unchecked entries to
// (bit for bit) and the baseline of benchmarks/cpp/bench_flocking.cpp. Not part of the library.
#pragma once

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <vector>

#include "swarmfly/check.hpp"
#include "swarmfly/flocking.hpp"

namespace swarmfly {
namespace legacy {

namespace detail {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
// Below this distance a relative position has no usable bearing.
constexpr double kTinyDistance = 1e-9;

inline double bearing(const Vec2& p) {
  return std::atan2(p.y(), p.x());
}

// sqrt of the largest eigenvalue of a symmetric 2x2 matrix.
inline double max_sigma(const Mat2& c) {
  const double a = c(0, 0), d = c(1, 1), b = 0.5 * (c(0, 1) + c(1, 0));
  const double half = 0.5 * (a - d);
  const double lmax = 0.5 * (a + d) + std::sqrt(half * half + b * b);
  return std::sqrt(std::max(0.0, lmax));
}

inline void check_obs(const std::vector<NeighbourEstimate>& obs) {
  // The field name is built only on failure: this runs on every call of the law.
  auto field = [](std::size_t i, const char* what) {
    return "obs[" + std::to_string(i) + "]." + what;
  };
  for (std::size_t i = 0; i < obs.size(); ++i) {
    const auto& o = obs[i];
    if (!o.p.allFinite()) fail(field(i, "p"), "must be finite (contains NaN or inf)");
    if (!o.v.allFinite()) fail(field(i, "v"), "must be finite (contains NaN or inf)");
    if (!o.p_cov.allFinite()) fail(field(i, "p_cov"), "must be finite (contains NaN or inf)");
    const double scale = std::max(1.0, o.p_cov.cwiseAbs().maxCoeff());
    if (std::abs(o.p_cov(0, 1) - o.p_cov(1, 0)) > 1e-9 * scale)
      fail(field(i, "p_cov"), "must be symmetric");
    const double det = o.p_cov(0, 0) * o.p_cov(1, 1) - o.p_cov(0, 1) * o.p_cov(1, 0);
    if (o.p_cov(0, 0) < 0.0 || o.p_cov(1, 1) < 0.0 || det < -1e-12 * scale * scale)
      fail(field(i, "p_cov"), "must be positive semi-definite");
  }
}

inline double raw_weight(const FlockingParams& prm, double theta) {
  double w = 0.0;
  if (prm.weight_function) {
    w = prm.weight_function(theta);
  } else if (prm.weight_form == WeightForm::VonMises) {
    w = std::exp(prm.weight_kappa * (std::cos(theta) - 1.0));
  } else {
    w = 1.0 - (1.0 - prm.weight_rear_ratio) * theta / kPi;
  }
  if (!(w > 0.0) || !std::isfinite(w))
    fail("weight_function", "must return a finite value > 0, got " + fmt(w));
  return w;
}

// Distance rule: keep d_des to neighbour at p; returns g and its time derivative for p' = v.
inline void distance_rule(double d_keep, const Vec2& p, const Vec2& v, Vec2& g, Vec2& g_dot) {
  const double d = p.norm();
  const Vec2 u = p / d;
  g = (d - d_keep) * u;
  // d/dt [p - d_keep p/|p|] = v - d_keep (v - u (u.v)) / |p|
  g_dot = v - d_keep * (v - u * u.dot(v)) / d;
}

inline Vec2 perp(const Vec2& a) {
  return Vec2(-a.y(), a.x());
}

// Triangle rule: the point at distance d_des from both neighbours (an isosceles triangle with
// legs d_des and base |pj - pi|; equilateral at equilibrium), on the focal UAV's side of the
// base. Returns false when the base is too long (>= 2 sin(75 deg) d_des, see flocking.cpp).
inline bool triangle_rule(double d_des, const Vec2& pi, const Vec2& vi, const Vec2& pj,
                          const Vec2& vj, Vec2& q, Vec2& q_dot) {
  const Vec2 b = pj - pi;
  const double L = b.norm();
  // The base bound of cpp/src/flocking.cpp's kTriangleMaxBaseRatio (apex angle 150 deg), added
  // to this copy with it: the reference follows the law's definition, not its old bug.
  if (!(L > kTinyDistance) || L >= 1.9318516525781366 * d_des) return false;
  const Vec2 m = 0.5 * (pi + pj);
  const Vec2 n0 = perp(b) / L;
  const double h = std::sqrt(d_des * d_des - 0.25 * L * L);
  // The apex on the side of the base where the focal UAV (the origin) is.
  const double s = (-m.dot(n0) >= 0.0) ? 1.0 : -1.0;
  q = m + s * h * n0;
  const Vec2 b_dot = vj - vi;
  const Vec2 m_dot = 0.5 * (vi + vj);
  const double L_dot = b.dot(b_dot) / L;
  const double h_dot = -0.25 * L * L_dot / h;
  const Vec2 n0_dot = perp(b_dot) / L - perp(b) * (L_dot / (L * L));
  q_dot = m_dot + s * (h_dot * n0 + h * n0_dot);
  return true;
}

}  // namespace detail
using namespace detail;

inline std::vector<double> neighbour_weights(const FlockingParams& prm,
                                             const std::vector<double>& phi, double psi) {
  std::vector<double> w(phi.size());
  double sum = 0.0;
  for (std::size_t i = 0; i < phi.size(); ++i) {
    w[i] = raw_weight(prm, std::abs(wrap_angle(phi[i] - psi)));
    sum += w[i];
  }
  for (double& x : w) x /= sum;
  return w;
}

inline std::vector<int> select_neighbours(const FlockingParams& prm,
                                          const std::vector<NeighbourEstimate>& obs) {
  prm.validate();
  check_obs(obs);
  std::vector<int> cand;
  cand.reserve(obs.size());
  for (std::size_t i = 0; i < obs.size(); ++i) {
    const double d = obs[i].p.norm();
    if (d <= kTinyDistance || d > prm.perception_radius) continue;
    if (max_sigma(obs[i].p_cov) > prm.max_position_sigma) continue;
    cand.push_back(static_cast<int>(i));
  }
  if (prm.gabriel) {
    std::vector<int> kept;
    for (int j : cand) {
      const Vec2& pj = obs[j].p;
      bool blocked = false;
      for (int k : cand) {
        if (k == j) continue;
        const Vec2& pk = obs[k].p;
        // k strictly inside the disc with diameter 0..pj  <=>  angle 0-k-pj is obtuse.
        if (pk.dot(pk - pj) < -1e-9 * pj.squaredNorm()) {
          blocked = true;
          break;
        }
      }
      if (!blocked) kept.push_back(j);
    }
    cand.swap(kept);
  }
  // Distances and bearings once per candidate (atan2 dominated the cost of the walk below).
  std::vector<double> dist(obs.size()), phi(obs.size());
  for (int j : cand) {
    dist[j] = obs[j].p.norm();
    phi[j] = bearing(obs[j].p);
  }
  std::stable_sort(cand.begin(), cand.end(), [&](int a, int b) { return dist[a] < dist[b]; });
  // Greedy by distance, in groups of equal distance (relative 1e-9): a candidate is checked
  // against the neighbours taken from nearer groups only, and a group is taken whole (|N| may
  // exceed k on a tie at the k-th distance). So the result never depends on the input order,
  // and a mirror-symmetric neighbourhood gives a mirror-symmetric N.
  const double min_sep = prm.min_angular_separation_deg * kDeg - 1e-9;  // the law's kAngleTie
  std::vector<int> sel;
  sel.reserve(cand.size());
  std::size_t g0 = 0;
  while (g0 < cand.size() && static_cast<int>(sel.size()) < prm.k_neighbours) {
    const double d0 = dist[cand[g0]];
    std::size_t g1 = g0;
    while (g1 < cand.size() && dist[cand[g1]] - d0 <= 1e-9 * std::max(1.0, d0)) ++g1;
    const std::size_t taken = sel.size();
    for (std::size_t c = g0; c < g1; ++c) {
      const int j = cand[c];
      bool close = false;
      for (std::size_t s = 0; s < taken; ++s)
        if (std::abs(wrap_angle(phi[sel[s]] - phi[j])) < min_sep) {
          close = true;
          break;
        }
      if (!close) sel.push_back(j);
    }
    g0 = g1;
  }
  return sel;
}

inline double blind_spot_heading(double preferred, const std::vector<double>& bearings,
                                 double fov_deg, double margin_deg) {
  check_finite("preferred", preferred);
  const double half = (0.5 * (360.0 - fov_deg) + margin_deg) * kDeg;
  const double pref = wrap_angle(preferred);
  if (bearings.empty() || !(half > 0.0)) return pref;
  for (double b : bearings) check_finite("bearings", b);
  // Clearance of a bearing from the direction behind heading h.
  auto clearance = [&](double h) {
    double c = kPi;
    for (double b : bearings) c = std::min(c, std::abs(wrap_angle(b - h - kPi)));
    return c;
  };
  // The common case: nobody behind. The preferred heading deviates by 0, so no candidate can
  // beat it (up to the 1e-9 tie tolerance below); skip the O(B^2) search.
  if (clearance(pref) >= half + 1e-6) return pref;
  std::vector<double> cands{pref};
  std::vector<double> rear;
  for (double b : bearings) {
    cands.push_back(wrap_angle(b + kPi + half));
    cands.push_back(wrap_angle(b + kPi - half));
    rear.push_back(wrap_angle(b));
  }
  // Fallback candidates for the max-min clearance: headings whose rear direction bisects two
  // bearing-adjacent neighbours (the rear direction h + pi midway between them).
  std::sort(rear.begin(), rear.end());
  for (std::size_t i = 0; i < rear.size(); ++i) {
    const double a = rear[i];
    const double b = (i + 1 < rear.size()) ? rear[i + 1] : rear[0] + 2.0 * kPi;
    cands.push_back(wrap_angle(0.5 * (a + b) - kPi));
  }
  constexpr double tol = 1e-9;
  double best = pref, best_dev = 1e300, best_clear = -1.0;
  bool found = false;
  for (double h : cands) {
    const double c = clearance(h);
    if (c < half - tol) continue;
    const double dev = std::abs(wrap_angle(h - pref));
    if (!found || dev < best_dev - tol || (std::abs(dev - best_dev) <= tol && c > best_clear)) {
      best = h;
      best_dev = dev;
      best_clear = c;
      found = true;
    }
  }
  if (found) return best;
  for (double h : cands) {
    const double c = clearance(h);
    const double dev = std::abs(wrap_angle(h - pref));
    if (c > best_clear + tol || (std::abs(c - best_clear) <= tol && dev < best_dev)) {
      best = h;
      best_dev = dev;
      best_clear = c;
    }
  }
  return best;
}

inline FlockingOutput flocking_command(const FlockingParams& prm,
                                       const std::vector<NeighbourEstimate>& obs,
                                       const Vec2& goal_rel, bool goal_is_target) {
  check_finite("goal_rel", goal_rel);
  FlockingOutput out;
  out.selected = legacy::select_neighbours(prm, obs);  // validates prm and obs
  const std::vector<int>& sel = out.selected;
  const std::size_t n = sel.size();

  // eq:vg and the target joining N inside d_min.
  const double r_t = goal_rel.norm();
  out.v_g = group_speed(prm, r_t);
  out.target_in_n = goal_is_target && r_t <= prm.d_min && r_t > kTinyDistance;

  // Group heading Psi: from the centroid of N (the focal UAV itself if N is empty) to the goal.
  Vec2 centroid = Vec2::Zero();
  for (int j : sel) centroid += obs[j].p;
  if (n > 0) centroid /= static_cast<double>(n);
  Vec2 to_goal = goal_rel - centroid;
  if (to_goal.norm() <= kTinyDistance) to_goal = goal_rel;
  out.psi = to_goal.norm() > kTinyDistance ? bearing(to_goal) : 0.0;

  // Weights of eq:weight over N (the target last when it joined N).
  std::vector<double> phi(n);
  for (std::size_t i = 0; i < n; ++i) phi[i] = bearing(obs[sel[i]].p);
  std::vector<double> phi_w = phi;
  if (out.target_in_n) phi_w.push_back(bearing(goal_rel));
  std::vector<double> w = legacy::neighbour_weights(prm, phi_w, out.psi);
  if (out.target_in_n) {
    out.target_weight = w.back();
    w.pop_back();
  }
  out.weights = w;

  // Geometric rules g: each neighbour is paired with its bearing-adjacent neighbours on either
  // side (cyclic order); each pair within triangle_angle gives a triangle apex, and g is the
  // mean of the apexes; without a usable pair, the distance rule.
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return phi[a] < phi[b] || (phi[a] == phi[b] && a < b);
  });
  std::vector<std::size_t> rank(n);
  for (std::size_t r = 0; r < n; ++r) rank[order[r]] = r;
  const double tri_max = prm.triangle_angle_deg * kDeg + 1e-9;  // the law's kAngleTie
  out.rules.assign(n, static_cast<int>(Rule::Distance));
  Vec2 r_d = Vec2::Zero(), r_d_dot = Vec2::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const NeighbourEstimate& oi = obs[sel[i]];
    Vec2 g = Vec2::Zero(), g_dot = Vec2::Zero();
    int used = 0;
    if (n >= 2) {
      const std::size_t prev = order[(rank[i] + n - 1) % n];
      const std::size_t next = order[(rank[i] + 1) % n];
      std::size_t partners[2] = {prev, next};
      const int np = (prev == next) ? 1 : 2;
      for (int k = 0; k < np; ++k) {
        const std::size_t j = partners[k];
        if (std::abs(wrap_angle(phi[j] - phi[i])) > tri_max) continue;
        const NeighbourEstimate& oj = obs[sel[j]];
        Vec2 q, q_dot;
        if (!triangle_rule(prm.d_des, oi.p, oi.v, oj.p, oj.v, q, q_dot)) continue;
        g += q;
        g_dot += q_dot;
        ++used;
      }
    }
    if (used > 0) {
      g /= static_cast<double>(used);
      g_dot /= static_cast<double>(used);
      out.rules[i] = static_cast<int>(Rule::Triangle);
    } else {
      distance_rule(prm.d_des, oi.p, oi.v, g, g_dot);
    }
    r_d += w[i] * g;
    r_d_dot += w[i] * g_dot;
  }
  Vec2 u_t = Vec2::Zero();
  if (out.target_in_n) {
    // The target keeps the UAV at d_min; its velocity is unknown here, so g_dot = 0.
    u_t = goal_rel / r_t;
    r_d += out.target_weight * (r_t - prm.d_min) * u_t;
  }
  out.r_d = r_d;
  out.r_d_dot = r_d_dot;

  // eq:control: v_d = -kp e_p - kv e_v + v_G with e_p = -r_d, e_v = -r_d_dot.
  Vec2 v = prm.kp * r_d + prm.kv * r_d_dot + out.v_g * Vec2(std::cos(out.psi), std::sin(out.psi));
  // Emergency separation from any tracked UAV (trusted or not) closer than safety_distance.
  for (const auto& o : obs) {
    const double d = o.p.norm();
    if (d > kTinyDistance && d < prm.safety_distance) {
      v -= prm.safety_gain * (prm.safety_distance - d) * o.p / d;
      out.safety_active = true;
    }
  }
  if (out.target_in_n) {
    const double toward = v.dot(u_t);
    if (toward > 0.0) v -= toward * u_t;  // never close on a target inside d_min
  }
  const double speed = v.norm();
  if (speed > prm.v_max) {
    v *= prm.v_max / speed;
    out.speed_limited = true;
  }
  out.v_d = v;

  // Heading: face Psi unless a tracked UAV within heading_radius would fall in the blind spot.
  std::vector<double> bearings;
  for (const auto& o : obs) {
    const double d = o.p.norm();
    if (d > kTinyDistance && d <= prm.heading_radius) bearings.push_back(bearing(o.p));
  }
  if (goal_is_target && r_t > kTinyDistance && r_t <= prm.heading_radius)
    bearings.push_back(bearing(goal_rel));
  out.heading = legacy::blind_spot_heading(out.psi, bearings, prm.fov_deg, prm.blind_margin_deg);
  return out;
}

// Algorithm 1's get_nbhd + tf_to_nb of velocity.cpp at be307f7, on the legacy selection.
inline std::vector<NeighbourEstimate> neighbourhood_of(const FlockingParams& prm,
                                                       const std::vector<NeighbourEstimate>& obs,
                                                       const std::vector<int>& nf, std::size_t i) {
  const NeighbourEstimate& oi = obs[i];
  std::vector<NeighbourEstimate> cand;
  cand.reserve(obs.size() + 1);
  for (std::size_t j = 0; j < obs.size(); ++j)
    if (j != i) {
      NeighbourEstimate r = obs[j];
      r.p = obs[j].p - oi.p;
      r.v = obs[j].v - oi.v;
      cand.push_back(r);
    }
  const bool mutual = std::find(nf.begin(), nf.end(), static_cast<int>(i)) != nf.end();
  const std::vector<int> sel = legacy::select_neighbours(prm, cand);
  std::vector<NeighbourEstimate> nb;
  nb.reserve(sel.size() + 1);
  for (int s : sel) nb.push_back(cand[static_cast<std::size_t>(s)]);
  if (mutual) {
    NeighbourEstimate f;
    f.id = -1;
    f.p = -oi.p;
    f.v = -oi.v;
    f.p_cov = oi.p_cov;
    nb.push_back(f);
  }
  return nb;
}

}  // namespace legacy
}  // namespace swarmfly
