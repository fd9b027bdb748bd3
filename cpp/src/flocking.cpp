// The paper's flocking law; see cpp/include/swarmfly/flocking.hpp and docs/model/controller.md.
#include "swarmfly/flocking.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>
#include <utility>

#include "swarmfly/check.hpp"

namespace swarmfly {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
// Below this distance a relative position has no usable bearing.
constexpr double kTinyDistance = 1e-9;

// wrap_angle, inlined into the loops of this file.
inline double wrap(double a) {
  // Fast paths for the common inputs (wrapped angles and their differences); exact, so equal
  // to the general branch: a -/+ 2 pi has no rounding error for |a| in [pi, 4 pi] (Sterbenz).
  if (a > -kPi && a <= kPi) return a;
  if (a > kPi && a <= 3.0 * kPi) return a - 2.0 * kPi;
  if (a <= -kPi && a > -3.0 * kPi) return a + 2.0 * kPi;
  double r = std::remainder(a, 2.0 * kPi);  // in [-pi, pi]
  if (r <= -kPi) r += 2.0 * kPi;
  return r;
}

double bearing(const Vec2& p) {
  return std::atan2(p.y(), p.x());
}

// sqrt of the largest eigenvalue of a symmetric 2x2 matrix.
double max_sigma(const Mat2& c) {
  const double a = c(0, 0), d = c(1, 1), b = 0.5 * (c(0, 1) + c(1, 0));
  const double half = 0.5 * (a - d);
  const double lmax = 0.5 * (a + d) + std::sqrt(half * half + b * b);
  return std::sqrt(std::max(0.0, lmax));
}

void check_obs(const std::vector<NeighbourEstimate>& obs) {
  // The field name is built only on failure: this runs on every call of the law.
  auto field = [](std::size_t i, const char* what) {
    return "obs[" + std::to_string(i) + "]." + what;
  };
  for (std::size_t i = 0; i < obs.size(); ++i) {
    const auto& o = obs[i];
    if (!within_magnitude(o.p.x()) || !within_magnitude(o.p.y()))
      check_magnitude(field(i, "p").c_str(), o.p);
    if (!within_magnitude(o.v.x()) || !within_magnitude(o.v.y()))
      check_magnitude(field(i, "v").c_str(), o.v);
    if (const char* why = psd2_fault(o.p_cov)) fail(field(i, "p_cov"), why);
  }
}

double raw_weight(const FlockingParams& prm, double theta) {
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
// d = |p| (given: computed once per entry).
__attribute__((always_inline)) inline void distance_rule(double d_keep, const Vec2& p, double d,
                                                         const Vec2& v, Vec2& g, Vec2& g_dot) {
  const Vec2 u = p / d;
  g = (d - d_keep) * u;
  // d/dt [p - d_keep p/|p|] = v - d_keep (v - u (u.v)) / |p|
  g_dot = v - d_keep * (v - u * u.dot(v)) / d;
}

Vec2 perp(const Vec2& a) {
  return Vec2(-a.y(), a.x());
}

// Longest base of the triangle rule over d_des: 2 sin(75 deg), an apex angle of 150 deg, where
// the apex is still d_des cos(75 deg) = 0.26 d_des from the base. Towards a base of 2 d_des
// the triangle degenerates: its height h -> 0 and the apex velocity h_dot = -L L_dot / (4 h)
// grows without bound (r_d_dot reached 1.8e3 m/s at L = 2 d_des - 1e-6), then the rule
// vanishes. Past 150 deg the triangle is "inefficient" in the paper's words and the distance
// rule keeps d_des instead; |h_dot| <= 1.87 |L_dot|. The same literal in the NumPy reference.
constexpr double kTriangleMaxBaseRatio = 1.9318516525781366;

// Angles within this of an angular threshold count on its inclusive side [rad].
constexpr double kAngleTie = 1e-9;

// Triangle rule: the point at distance d_des from both neighbours (an isosceles triangle with
// legs d_des and base |pj - pi|; equilateral at equilibrium), on the focal UAV's side of the
// base. Returns false when the base is too long (>= kTriangleMaxBaseRatio d_des) for a
// well-conditioned apex.
// `symmetric` (if given) tells whether swapping i and j gives the very same q and q_dot, bit for
// bit: every term flips sign exactly in pairs, except the side test when the origin lies
// exactly on the base line (m.n0 = 0 picks +n0 in both orders, so opposite apexes).
// always_inline: with the law's several instantiations GCC would otherwise call it out of
// line (results through memory), as it would the lambdas below.
// d_des_sq = d_des * d_des and base_max = kTriangleMaxBaseRatio * d_des (TriangleConsts),
// formed once per call of the law rather than once per pair (GCC did not hoist them).
struct TriangleConsts {
  double d_des_sq, base_max;
  explicit TriangleConsts(double d_des)
      : d_des_sq(d_des * d_des), base_max(kTriangleMaxBaseRatio * d_des) {}
};
__attribute__((always_inline)) inline bool triangle_rule(const TriangleConsts& tc, const Vec2& pi,
                                                         const Vec2& vi, const Vec2& pj,
                                                         const Vec2& vj, Vec2& q, Vec2& q_dot,
                                                         bool* symmetric = nullptr) {
  const Vec2 b = pj - pi;
  const double L = b.norm();
  if (!(L > kTinyDistance) || L >= tc.base_max) return false;
  const Vec2 m = 0.5 * (pi + pj);
  const Vec2 n0 = perp(b) / L;
  const double h = std::sqrt(tc.d_des_sq - 0.25 * L * L);
  // The apex on the side of the base where the focal UAV (the origin) is.
  const double side = m.dot(n0);
  if (symmetric) *symmetric = side != 0.0;
  const double s = (-side >= 0.0) ? 1.0 : -1.0;
  q = m + s * h * n0;
  const Vec2 b_dot = vj - vi;
  const Vec2 m_dot = 0.5 * (vi + vj);
  const double L_dot = b.dot(b_dot) / L;
  const double h_dot = -0.25 * L * L_dot / h;
  const Vec2 n0_dot = perp(b_dot) / L - perp(b) * (L_dot / (L * L));
  q_dot = m_dot + s * (h_dot * n0 + h * n0_dot);
  return true;
}

// group_speed, inlined into the law (the public one is called through the PLT).
inline double group_speed_core(const FlockingParams& prm, double r) {
  if (r <= prm.d_min) return 0.0;
  if (r > prm.d_max) return prm.v_D;
  return prm.v_D * (r - prm.d_min) / (prm.d_max - prm.d_min);
}

}  // namespace

void FlockingParams::validate() const {
  check_positive("d_des", d_des);
  check_nonnegative("v_D", v_D);
  check_nonnegative("kp", kp);
  check_nonnegative("kv", kv);
  check_nonnegative("d_min", d_min);
  check_positive("d_max", d_max);
  if (!(d_min < d_max))
    fail("d_min", "must be < d_max, got d_min = " + fmt(d_min) + ", d_max = " + fmt(d_max));
  if (k_neighbours < 1) fail("k_neighbours", "must be >= 1, got " + std::to_string(k_neighbours));
  check_positive("perception_radius", perception_radius);
  check_finite("min_angular_separation_deg", min_angular_separation_deg);
  check_range("min_angular_separation_deg", min_angular_separation_deg, 0.0, 179.0);
  check_positive("max_position_sigma", max_position_sigma);
  check_finite("triangle_angle_deg", triangle_angle_deg);
  check_range("triangle_angle_deg", triangle_angle_deg, 0.0, 180.0);
  if (weight_form != WeightForm::VonMises && weight_form != WeightForm::Linear)
    fail("weight_form", "unknown form " + std::to_string(static_cast<int>(weight_form)));
  check_positive("weight_kappa", weight_kappa);
  // exp(-2 kappa), the weight straight behind, underflows to 0 beyond kappa ~ 372.
  check_at_most("weight_kappa", weight_kappa, 300.0, "300",
                "the weight straight behind, exp(-2 kappa), would underflow to 0");
  check_positive("weight_rear_ratio", weight_rear_ratio);
  // 1 - (1 - r) is r only for r >= the machine epsilon: 1e-17 had made the weight straight
  // behind 0, refused later as a weight_function's (a field the user never set).
  if (!(weight_rear_ratio >= std::numeric_limits<double>::epsilon()))
    fail("weight_rear_ratio",
         "must be >= 2.220446049250313e-16 (the machine epsilon: below, "
         "1 - (1 - r) rounds the weight straight behind to 0), got " +
             fmt(weight_rear_ratio));
  if (!(weight_rear_ratio < 1.0))
    fail("weight_rear_ratio",
         "must be < 1 (strictly falling weights), got " + fmt(weight_rear_ratio));
  check_nonnegative("safety_distance", safety_distance);
  check_nonnegative("safety_gain", safety_gain);
  check_positive("v_max", v_max);
  // v_d is clipped to v_max, so a group speed above it could never be flown (and eq:cvr,
  // measured against v_D, could never reach 1).
  if (v_D > v_max)
    fail("v_D",
         "must be <= v_max (" + fmt(v_max) + "): the command is clipped to v_max, got " + fmt(v_D));
  check_positive("a_max", a_max);
  check_finite("fov_deg", fov_deg);
  if (!(fov_deg > 0.0 && fov_deg <= 360.0))
    fail("fov_deg", "must lie in (0, 360], got " + fmt(fov_deg));
  check_nonnegative("blind_margin_deg", blind_margin_deg);
  check_nonnegative("heading_radius", heading_radius);
  // Lengths, speeds and gains within the inputs' bound: beyond it the law's products
  // overflow (d_des = 1e300 gave a NaN command).
  const std::pair<const char*, double> bounded[] = {
      {"d_des", d_des},
      {"v_D", v_D},
      {"kp", kp},
      {"kv", kv},
      {"d_min", d_min},
      {"d_max", d_max},
      {"perception_radius", perception_radius},
      {"max_position_sigma", max_position_sigma},
      {"safety_distance", safety_distance},
      {"safety_gain", safety_gain},
      {"v_max", v_max},
      {"a_max", a_max},
      {"heading_radius", heading_radius},
  };
  for (const auto& [name, v] : bounded)
    check_at_most(name, v, kMaxMagnitude, "1e150", "the law's products would overflow");
}

double wrap_angle(double a) {
  return wrap(a);
}

// The checked entries validate their params and arguments as flocking_command does: a NaN
// distance had given a NaN speed, weight_kappa = -5 weights rising with theta, a NaN
// bearing an error naming weight_function.
double group_speed(const FlockingParams& prm, double r) {
  prm.validate();
  if (!(r >= 0.0) || !std::isfinite(r)) fail("r", "must be finite and >= 0, got " + fmt(r));
  return group_speed_core(prm, r);
}

std::vector<double> neighbour_weights(const FlockingParams& prm, const std::vector<double>& phi,
                                      double psi) {
  prm.validate();
  for (double x : phi) check_finite("phi", x);
  check_finite("psi", psi);
  std::vector<double> w(phi.size());
  double sum = 0.0;
  for (std::size_t i = 0; i < phi.size(); ++i) {
    w[i] = raw_weight(prm, std::abs(wrap(phi[i] - psi)));
    sum += w[i];
  }
  for (double& x : w) x /= sum;
  return w;
}

namespace {

// The scratch buffers of the selection (cand, cand_d, sorted_p, sel_u) and of the law (w, un,
// order, key, g_sum, g_dot_sum, used) grow together, in two groups, and never shrink: one size
// test per call and group (that of the group's first buffer; a copied or moved-from workspace
// stays consistent), after which the hot loops index plain arrays, which the compiler can keep
// in registers (no reload of a vector's data pointer after a store through another one), and a
// call after a larger scene does not pay std::vector's value-initialising growth again.
__attribute__((noinline)) void grow_selection_buffers(FlockingWorkspace& ws, std::size_t n) {
  ws.cand.resize(n);
  ws.cand_d.resize(n);
  ws.sorted_p.resize(n);
  ws.sel_u.resize(n);
}

__attribute__((noinline)) void grow_law_buffers(FlockingWorkspace& ws, std::size_t n) {
  ws.w.resize(n + 1);
  ws.un.resize(n);
  ws.order.resize(n);
  ws.key.resize(n);
  ws.g_sum.resize(n);
  ws.g_dot_sum.resize(n);
  ws.used.resize(n);
}

// v = the n values f(0), ..., f(n-1) (f is called once per index, in increasing order, so it
// may carry a computation along): the elements v already has are overwritten, a surplus
// is cut (inline), and only the new tail goes through push_back (whose growth path GCC keeps
// out of line). Cheaper than clear + n push_backs, resize (value-initialises through an
// out-of-line call whenever it grows) or assign (memmove calls) for the handful of entries here.
template <class T, class F>
__attribute__((always_inline)) inline void set_small(std::vector<T>& v, std::size_t n, F&& f) {
  const std::size_t keep = std::min(v.size(), n);
  T* d = v.data();
  for (std::size_t i = 0; i < keep; ++i) d[i] = f(i);
  if (v.size() > n) v.erase(v.begin() + static_cast<std::ptrdiff_t>(n), v.end());
  for (std::size_t i = keep; i < n; ++i) v.push_back(f(i));
}

// A pseudo-angle of a nonzero vector: strictly increasing in atan2(y, x) over (-pi, pi]
// (in (-2, 2]; y = +-0 with x < 0 gives +-2 like atan2's +-pi), without a transcendental
// call. Only the bearing ORDER of N uses it.
inline double pseudo_angle(const Vec2& a) {
  return std::copysign(1.0 - a.x() / (std::abs(a.x()) + std::abs(a.y())), a.y());
}

// The params-derived cosines of the angular thresholds (recomputed only when they change):
//   |angle(a, b)| <  min_sep - kAngleTie     <=>  a.b >  cos(min_sep - kAngleTie)  (in [0, pi])
//   |angle(a, b)| <= tri_max + kAngleTie     <=>  a.b >= cos(tri_max + kAngleTie)
//   clearance of b from the rear of h >= half + 1e-6  <=>  -(b.h) <= cos(half + 1e-6)
__attribute__((noinline)) void refresh_cosines(const FlockingParams& prm, FlockingWorkspace& ws) {
  ws.cached_deg[0] = prm.min_angular_separation_deg;
  ws.cached_deg[1] = prm.triangle_angle_deg;
  ws.cached_deg[2] = prm.fov_deg;
  ws.cached_deg[3] = prm.blind_margin_deg;
  // An angle within kAngleTie of a threshold counts on its inclusive side (kept apart, used
  // for a triangle): on an exact lattice (bearings 30 deg apart) a threshold of 60 or 120 deg
  // would otherwise be decided by the last bit of a norm.
  ws.cos_sep = std::cos(prm.min_angular_separation_deg * kDeg - kAngleTie);
  ws.cos_tri = std::cos(std::min(prm.triangle_angle_deg * kDeg + kAngleTie, kPi));
  const double clear = (0.5 * (360.0 - prm.fov_deg) + prm.blind_margin_deg) * kDeg + 1e-6;
  ws.clear_usable = clear <= kPi;
  ws.cos_clear = ws.clear_usable ? std::cos(clear) : -1.0;
}

// Which of the cached cosines a call reads (cache_cosines compares only their thresholds).
enum CosineNeed : unsigned {
  kNeedSep = 1u,    ///< cos_sep (the selection)
  kNeedTri = 2u,    ///< cos_tri (the triangle pairs)
  kNeedClear = 4u,  ///< cos_clear, clear_usable (the heading)
};

// The check is inline (one compare per threshold the call reads), the recomputation out of
// line. Each cosine is a function of its own threshold(s) only and refresh_cosines sets all
// of them with all of cached_deg, so when the thresholds a call reads match cached_deg, the
// cosines it reads are current, whatever the others are (a later call that reads those
// compares them itself). Algorithm 1's views read cos_sep (selection) or cos_tri (law) only.
inline void cache_cosines(const FlockingParams& prm, FlockingWorkspace& ws, unsigned need) {
  if (((need & kNeedSep) == 0u || prm.min_angular_separation_deg == ws.cached_deg[0]) &&
      ((need & kNeedTri) == 0u || prm.triangle_angle_deg == ws.cached_deg[1]) &&
      ((need & kNeedClear) == 0u ||
       (prm.fov_deg == ws.cached_deg[2] && prm.blind_margin_deg == ws.cached_deg[3])))
    return;
  refresh_cosines(prm, ws);
}

// How the cores read the positions and velocities of obs: from a NeighbourEstimate list (the
// public entries) or from plain arrays (FlockingObsArrays: Algorithm 1's pair table, with no
// NeighbourEstimate built per view). The same values either way, so the same results.
struct ListAccess {
  const NeighbourEstimate* o;
  const Vec2& p(std::size_t j) const { return o[j].p; }
  const Vec2& v(std::size_t j) const { return o[j].v; }
};
struct ArrayAccess {
  const Vec2* pp;
  const Vec2* vv;
  const Vec2& p(std::size_t j) const { return pp[j]; }
  const Vec2& v(std::size_t j) const { return vv[j]; }
};

// The selection on precomputed geometry (flocking_geometry) of the m entries of obs: dist, u
// and trusted. The angular separation is a dot product of unit vectors against cos(min_sep).
template <class Access>
__attribute__((always_inline)) inline void select_core(const FlockingParams& prm, std::size_t m,
                                                       const Access& obs, const double* dist,
                                                       const Vec2* u, const unsigned char* trusted,
                                                       FlockingWorkspace& ws,
                                                       std::vector<int>& sel) {
  // The candidates sorted by distance, with their distances and positions alongside.
  if (ws.cand.size() < m) grow_selection_buffers(ws, m);
  int* cand = ws.cand.data();
  double* cd = ws.cand_d.data();
  Vec2* cp = ws.sorted_p.data();
  const double radius = prm.perception_radius;
  std::size_t nc = 0;
  // Filter and stable insertion sort in one pass (ascending distance; equal distances keep
  // the input order): the same comparisons, in the same order, as sorting the filtered list.
  for (std::size_t i = 0; i < m; ++i) {
    const double d = dist[i];
    if (d <= kTinyDistance || d > radius || !trusted[i]) continue;
    std::size_t b = nc++;
    for (; b > 0 && d < cd[b - 1]; --b) {
      cand[b] = cand[b - 1];
      cd[b] = cd[b - 1];
      cp[b] = cp[b - 1];
    }
    cand[b] = static_cast<int>(i);
    cd[b] = d;
    cp[b] = obs.p(i);
  }
  // Sorted first: the Gabriel filter keeps the order, and only a nearer candidate can block.
  if (prm.gabriel && nc > 1) {
    // The kept ones are compacted in place (nk <= a); cp stays whole. The nearest has no
    // nearer candidate: it is kept where it is, untested.
    std::size_t nk = 1;
    for (std::size_t a = 1; a < nc; ++a) {
      const Vec2 pj = cp[a];
      const double tol = -1e-9 * pj.squaredNorm();
      bool blocked = false;
      // k strictly inside the disc with diameter 0..pj  <=>  angle 0-k-pj is obtuse, which
      // needs |pk|^2 < pk.pj - 1e-9 |pj|^2, so |pk| < |pj| (1 - ~1e-9): k sorts before j.
      // The farther ones and the ties after j (whose test is >= -1e-14 |pj|^2 even after
      // rounding) cannot pass it, so testing them would change nothing. Every nearer one is
      // tested, blocked or not (no early exit): a handful of tests, cheaper than a
      // mispredicted branch.
      for (std::size_t b = 0; b < a; ++b) blocked |= cp[b].dot(cp[b] - pj) < tol;
      if (!blocked) {
        cand[nk] = cand[a];
        cd[nk] = cd[a];
        ++nk;
      }
    }
    nc = nk;
  }
  // Greedy by distance, in groups of equal distance (relative 1e-9): a candidate is checked
  // against the neighbours taken from nearer groups only, and a group is taken whole (|N| may
  // exceed k on a tie at the k-th distance). So the result never depends on the input order,
  // and a mirror-symmetric neighbourhood gives a mirror-symmetric N.
  // A zero separation drops nobody (the dot of two unit vectors may round above 1).
  const bool separate = prm.min_angular_separation_deg > 0.0;
  const double cos_sep = ws.cos_sep;
  const std::size_t k = static_cast<std::size_t>(prm.k_neighbours);  // >= 1 (validated)
  Vec2* su = ws.sel_u.data();  // unit bearings of the members taken so far
  // N is written over cand[0..ns) as it is taken: ns <= c, so no entry still to be read is
  // overwritten (cd, read ahead for the groups, is left alone).
  std::size_t ns = 0;
  std::size_t g0 = 0;
  while (g0 < nc && ns < k) {
    const double d0 = cd[g0];
    std::size_t g1 = g0 + 1;  // g0 ties with itself: it is in its own group
    while (g1 < nc && distances_tie(d0, cd[g1])) ++g1;
    const std::size_t taken = ns;
    for (std::size_t c = g0; c < g1; ++c) {
      const int j = cand[c];
      const Vec2 uj = u[static_cast<std::size_t>(j)];
      bool close = false;
      if (separate)
        for (std::size_t s = 0; s < taken; ++s) close |= su[s].dot(uj) > cos_sep;
      if (!close) {
        su[ns] = uj;
        cand[ns++] = j;
      }
    }
    g0 = g1;
  }
  set_small(sel, ns, [cand](std::size_t i) { return cand[i]; });
}

// blind_spot_heading without the checks, bearings in ws.bearings, candidates in ws.hcands.
double blind_spot_core(double preferred, const std::vector<double>& bearings, double fov_deg,
                       double margin_deg, FlockingWorkspace& ws) {
  const double half = (0.5 * (360.0 - fov_deg) + margin_deg) * kDeg;
  const double pref = wrap(preferred);
  if (bearings.empty() || !(half > 0.0)) return pref;
  // Clearance of a bearing from the direction behind heading h.
  auto clearance = [&](double h) {
    double c = kPi;
    for (double b : bearings) c = std::min(c, std::abs(wrap(b - h - kPi)));
    return c;
  };
  // The common case: nobody behind. The preferred heading deviates by 0, so no candidate can
  // beat it (up to the 1e-9 tie tolerance below); skip the O(B^2) search.
  if (clearance(pref) >= half + 1e-6) return pref;
  std::vector<double>& cands = ws.hcands;
  std::vector<double>& rear = ws.rear;
  const std::size_t nb = bearings.size();
  cands.resize(1 + 3 * nb);
  rear.resize(nb);
  cands[0] = pref;
  for (std::size_t k = 0; k < nb; ++k) {
    const double b = bearings[k];
    cands[1 + 2 * k] = wrap(b + kPi + half);
    cands[2 + 2 * k] = wrap(b + kPi - half);
    rear[k] = wrap(b);
  }
  // Fallback candidates for the max-min clearance: headings whose rear direction bisects two
  // bearing-adjacent neighbours (the rear direction h + pi midway between them).
  std::sort(rear.begin(), rear.end());
  for (std::size_t i = 0; i < rear.size(); ++i) {
    const double a = rear[i];
    const double b = (i + 1 < rear.size()) ? rear[i + 1] : rear[0] + 2.0 * kPi;
    cands[1 + 2 * nb + i] = wrap(0.5 * (a + b) - kPi);
  }
  constexpr double tol = 1e-9;
  double best = pref, best_dev = 1e300, best_clear = -1.0;
  bool found = false;
  for (double h : cands) {
    // The same choice as evaluating every candidate, with two exact shortcuts: a candidate
    // deviating by more than best_dev + tol can win neither outright nor on a tie, and the
    // clearance of an inadmissible one (below half - tol) need not be completed.
    const double dev = std::abs(wrap(h - pref));
    if (found && dev > best_dev + tol) continue;
    double c = kPi;
    for (double b : bearings) {
      c = std::min(c, std::abs(wrap(b - h - kPi)));
      if (c < half - tol) break;
    }
    if (c < half - tol) continue;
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
    const double dev = std::abs(wrap(h - pref));
    if (c > best_clear + tol || (std::abs(c - best_clear) <= tol && dev < best_dev)) {
      best = h;
      best_dev = dev;
      best_clear = c;
    }
  }
  return best;
}

// Runs f on this thread's workspace of the checked entries (no allocation once grown), or on
// a fresh one when re-entered (a weight_function calling the law).
template <class F>
auto with_workspace(F&& f) {
  thread_local FlockingWorkspace tl_ws;
  thread_local bool busy = false;
  if (busy) {
    FlockingWorkspace local;
    return f(local);
  }
  busy = true;
  struct Release {
    ~Release() { busy = false; }
  } release;
  return f(tl_ws);
}

}  // namespace

void flocking_geometry(const FlockingParams& prm, const std::vector<NeighbourEstimate>& obs,
                       FlockingWorkspace& ws) {
  const std::size_t m = obs.size();
  ws.dist.resize(m);
  ws.u.resize(m);
  ws.trusted.resize(m);
  ws.phi.resize(m);
  // Plain pointers and a local threshold: the unsigned char store (trusted) may alias
  // anything, so vector indexing would reload every data pointer and the params field after
  // it; phi is set to NaN in the same pass (no out-of-line assign).
  const NeighbourEstimate* o = obs.data();
  double* dist = ws.dist.data();
  Vec2* u = ws.u.data();
  unsigned char* trusted = ws.trusted.data();
  double* phi = ws.phi.data();
  const double max_sigma_ok = prm.max_position_sigma;
  for (std::size_t j = 0; j < m; ++j) {
    const double d = o[j].p.norm();
    dist[j] = d;
    u[j] = d > kTinyDistance ? Vec2(o[j].p / d) : Vec2::Zero();
    trusted[j] = max_sigma(o[j].p_cov) <= max_sigma_ok ? 1 : 0;
    phi[j] = std::numeric_limits<double>::quiet_NaN();
  }
}

void select_neighbours_unchecked(const FlockingParams& prm,
                                 const std::vector<NeighbourEstimate>& obs, FlockingWorkspace& ws,
                                 std::vector<int>& sel, bool geometry_given) {
  if (!geometry_given) flocking_geometry(prm, obs, ws);
  cache_cosines(prm, ws, kNeedSep);
  select_core(prm, obs.size(), ListAccess{obs.data()}, ws.dist.data(), ws.u.data(),
              ws.trusted.data(), ws, sel);
}

void select_neighbours_unchecked(const FlockingParams& prm, const FlockingObsArrays& obs,
                                 FlockingWorkspace& ws, std::vector<int>& sel) {
  cache_cosines(prm, ws, kNeedSep);
  select_core(prm, obs.size, ArrayAccess{obs.p, obs.v}, obs.dist, obs.u, obs.trusted, ws, sel);
}

std::vector<int> select_neighbours(const FlockingParams& prm,
                                   const std::vector<NeighbourEstimate>& obs) {
  prm.validate();
  check_obs(obs);
  std::vector<int> sel;
  with_workspace([&](FlockingWorkspace& ws) { select_neighbours_unchecked(prm, obs, ws, sel); });
  return sel;
}

double blind_spot_heading(double preferred, const std::vector<double>& bearings, double fov_deg,
                          double margin_deg) {
  check_finite("preferred", preferred);
  if (!(fov_deg > 0.0 && fov_deg <= 360.0))
    fail("fov_deg", "must lie in (0, 360], got " + fmt(fov_deg));
  if (!(margin_deg >= 0.0) || !std::isfinite(margin_deg))
    fail("margin_deg", "must be finite and >= 0, got " + fmt(margin_deg));
  const double half = (0.5 * (360.0 - fov_deg) + margin_deg) * kDeg;
  if (bearings.empty() || !(half > 0.0)) return wrap(preferred);
  for (double b : bearings) check_finite("bearings", b);
  return with_workspace([&](FlockingWorkspace& ws) {
    return blind_spot_core(preferred, bearings, fov_deg, margin_deg, ws);
  });
}

namespace {

// The cosines a law call reads: cos_tri always, cos_sep when it runs the selection, cos_clear
// when it computes the heading.
inline void law_cosines(const FlockingParams& prm, FlockingWorkspace& ws, unsigned flags) {
  unsigned need = kNeedTri;
  if ((flags & kFlockingSelectionGiven) == 0u) need |= kNeedSep;
  if ((flags & kFlockingNoHeading) == 0u) need |= kNeedClear;
  cache_cosines(prm, ws, need);
}

// flocking_command_unchecked on the m entries of o with their geometry (dist, u_all, trusted;
// phi_all: the bearings once computed, NaN before, or nullptr: computed where needed, not kept).
// cache_cosines has run on ws (law_cosines). kFixed: kRuntimeFlags, or the flags themselves
// known at compile time (the controller's 0, Algorithm 1's combinations), so that the
// branches and the work a flag discards are compiled out of that instantiation (the same
// operations on what is kept).
constexpr unsigned kRuntimeFlags = ~0u;
template <class Access, unsigned kFixed = kRuntimeFlags>
__attribute__((always_inline)) inline void law_core(const FlockingParams& prm, std::size_t m,
                                                    const Access& o, const double* dist,
                                                    const Vec2* u_all, const unsigned char* trusted,
                                                    double* phi_all, const Vec2& goal_rel,
                                                    bool goal_is_target, FlockingWorkspace& ws,
                                                    FlockingOutput& out, unsigned flags) {
  if (kFixed != kRuntimeFlags) flags = kFixed;
  const bool heading = (flags & kFlockingNoHeading) == 0u;
  // Plain arrays and local copies of the params: the stores into out and ws below would
  // otherwise make the compiler reload every field and data pointer after each of them.
  const double d_des = prm.d_des, d_min = prm.d_min;
  std::vector<int>& sel_v = out.selected;
  if ((flags & kFlockingSelectionGiven) == 0u)
    select_core(prm, m, o, dist, u_all, trusted, ws, sel_v);
  const std::size_t n = sel_v.size();
  const int* sel = sel_v.data();
  out.target_weight = 0.0;
  out.speed_limited = false;
  out.safety_active = false;

  // eq:vg and the target joining N inside d_min.
  const double r_t = goal_rel.norm();
  out.v_g = group_speed_core(prm, r_t);
  const bool target_in_n = goal_is_target && r_t <= d_min && r_t > kTinyDistance;
  out.target_in_n = target_in_n;

  // One pass over N: the centroid for Psi (below), N's unit bearings gathered contiguous (read
  // by the weights and the pairs), their pseudo-angles (monotone in the bearing: no atan2) and
  // the bearing order, by insertion on (key, index): a strict total order, so the same as any
  // sort by it. The sums for the triangle apexes start at zero.
  if (ws.w.size() < n + 1) grow_law_buffers(ws, n);
  Vec2* un = ws.un.data();
  double* key = ws.key.data();
  int* order = ws.order.data();
  Vec2* g_sum = ws.g_sum.data();
  Vec2* g_dot_sum = ws.g_dot_sum.data();
  int* used = ws.used.data();
  Vec2 centroid = Vec2::Zero();
  for (std::size_t a = 0; a < n; ++a) {
    const std::size_t j = static_cast<std::size_t>(sel[a]);
    centroid += o.p(j);
    un[a] = u_all[j];
    const double ka = pseudo_angle(un[a]);
    key[a] = ka;
    std::size_t b = a;
    while (b > 0 && ka < key[static_cast<std::size_t>(order[b - 1])]) {
      order[b] = order[b - 1];
      --b;
    }
    order[b] = static_cast<int>(a);
    g_sum[a] = Vec2::Zero();
    g_dot_sum[a] = Vec2::Zero();
    used[a] = 0;
  }

  // Group heading Psi: from the centroid of N (the focal UAV itself if N is empty) to the goal.
  if (n > 0) centroid /= static_cast<double>(n);
  Vec2 to_goal = goal_rel - centroid;
  double to_goal_n = to_goal.norm();
  if (to_goal_n <= kTinyDistance) {
    to_goal = goal_rel;
    to_goal_n = r_t;
  }
  // Psi is an output: its one atan2 (skipped without the heading, see kFlockingNoHeading).
  // Everything else uses its unit vector u_psi.
  const bool psi_ok = to_goal_n > kTinyDistance;
  const double psi = !heading ? std::numeric_limits<double>::quiet_NaN()
                     : psi_ok ? bearing(to_goal)
                              : 0.0;
  out.psi = psi;
  const Vec2 u_psi = psi_ok ? Vec2(to_goal / to_goal_n) : Vec2(1.0, 0.0);
  // The goal's unit bearing (target weight, heading) is formed where it is read.
  const bool goal_bearing_ok = r_t > kTinyDistance;

  // Weights of eq:weight over N (the target last when it joined N), from the unit bearings:
  // cos(theta) = u . u_psi (VonMises: no angle at all), theta = atan2(|u x u_psi|, u . u_psi).
  const bool von_mises = !prm.weight_function && prm.weight_form == WeightForm::VonMises;
  const double kappa = prm.weight_kappa;
  auto weight_of = [&](const Vec2& ub) __attribute__((always_inline)) {
    const double c = ub.dot(u_psi);
    if (von_mises) {
      const double wv = std::exp(kappa * (c - 1.0));
      if (wv > 0.0) return wv;  // else underflow: raw_weight reports it, as the angle form did
    }
    const double s = std::abs(ub.x() * u_psi.y() - ub.y() * u_psi.x());
    return raw_weight(prm, std::atan2(s, c));
  };
  double* w = ws.w.data();
  double sum = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    w[i] = weight_of(un[i]);
    sum += w[i];
  }
  if (target_in_n) {
    w[n] = weight_of(Vec2(goal_rel / r_t));  // target_in_n: r_t > kTinyDistance
    sum += w[n];
  }
  // Normalised as they are written out (set_small calls its f once per index, in order);
  // with kFlockingCommandOnly each is normalised where r_d reads it (rule_of, below: the
  // same division w[i] / sum, one loop fewer).
  const bool lists = (flags & kFlockingCommandOnly) == 0u;
  if (lists) set_small(out.weights, n, [w, sum](std::size_t i) { return w[i] /= sum; });
  double target_weight = 0.0;
  if (target_in_n) {
    w[n] /= sum;
    target_weight = w[n];
    out.target_weight = target_weight;
  }

  // Geometric rules g: each neighbour is paired with its bearing-adjacent neighbours on either
  // side (cyclic order); each pair within triangle_angle gives a triangle apex, and g is the
  // mean of the apexes; without a usable pair, the distance rule.
  // |angle| <= tri_max as a dot product; 180 deg admits every pair (the dot may round below -1).
  const bool tri_all = prm.triangle_angle_deg >= 180.0;
  const double cos_tri = ws.cos_tri;
  // Each bearing-adjacent pair (edge e: order[e] -- order[e+1], cyclic; one edge for two
  // neighbours) serves both of its ends: its apex is computed once, from the first end, and
  // added to both ends' sums when the apex does not depend on the order (see triangle_rule;
  // otherwise recomputed from the second end). A member's sum has at most two terms (its
  // edges to the previous and the next in bearing), so the order they are added in does not
  // matter: x + y = y + x exactly.
  const std::size_t n_edges = n >= 3 ? n : (n == 2 ? 1 : 0);
  const TriangleConsts tc(d_des);
  for (std::size_t e = 0; e < n_edges; ++e) {
    const std::size_t a = static_cast<std::size_t>(order[e]);
    const std::size_t b = static_cast<std::size_t>(order[e + 1 < n ? e + 1 : 0]);
    if (!tri_all && !(un[b].dot(un[a]) >= cos_tri)) continue;
    const std::size_t ja = static_cast<std::size_t>(sel[a]);
    const std::size_t jb = static_cast<std::size_t>(sel[b]);
    const Vec2 &pa = o.p(ja), &va = o.v(ja), &pb = o.p(jb), &vb = o.v(jb);
    Vec2 q, q_dot;
    bool sym = true;
    if (!triangle_rule(tc, pa, va, pb, vb, q, q_dot, &sym)) continue;
    g_sum[a] += q;
    g_dot_sum[a] += q_dot;
    ++used[a];
    if (!sym) triangle_rule(tc, pb, vb, pa, va, q, q_dot);  // passes too: same |b|
    g_sum[b] += q;
    g_dot_sum[b] += q_dot;
    ++used[b];
  }
  // r_d and r_d_dot of eq:position_error, and each member's rule, written out as it is found
  // (with kFlockingCommandOnly not written: the same sums in the same order).
  Vec2 r_d = Vec2::Zero(), r_d_dot = Vec2::Zero();
  auto rule_of = [&](std::size_t i) __attribute__((always_inline)) {
    Vec2 g, g_dot;
    Rule rule = Rule::Triangle;
    if (used[i] > 0) {
      g = g_sum[i] / static_cast<double>(used[i]);
      g_dot = g_dot_sum[i] / static_cast<double>(used[i]);
    } else {
      const std::size_t j = static_cast<std::size_t>(sel[i]);
      distance_rule(d_des, o.p(j), dist[j], o.v(j), g, g_dot);
      rule = Rule::Distance;
    }
    const double wi = lists ? w[i] : w[i] / sum;  // normalised above, or here
    r_d += wi * g;
    r_d_dot += wi * g_dot;
    return static_cast<int>(rule);
  };
  if (lists) {
    set_small(out.rules, n, rule_of);
  } else {
    for (std::size_t i = 0; i < n; ++i) rule_of(i);
  }
  Vec2 u_t = Vec2::Zero();
  if (target_in_n) {
    // The target keeps the UAV at d_min; its velocity is unknown here, so g_dot = 0.
    u_t = goal_rel / r_t;
    r_d += target_weight * (r_t - d_min) * u_t;
  }
  out.r_d = r_d;
  out.r_d_dot = r_d_dot;

  // eq:control: v_d = -kp e_p - kv e_v + v_G with e_p = -r_d, e_v = -r_d_dot.
  Vec2 v = prm.kp * r_d + prm.kv * r_d_dot + out.v_g * u_psi;
  // Emergency separation from any tracked UAV (trusted or not) closer than safety_distance.
  const double safety_distance = prm.safety_distance, safety_gain = prm.safety_gain;
  bool safety_active = false;
  for (std::size_t j = 0; j < m; ++j) {
    const double d = dist[j];
    if (d > kTinyDistance && d < safety_distance) {
      const double push = safety_gain * (safety_distance - d);
      Vec2 term = push * o.p(j) / d;
      // push * p can overflow before the division by d (inf, and two such terms from
      // opposite sides NaN): then the unit vector first, each term at most 1e300. Otherwise
      // as it always was, the same bits.
      if (!std::isfinite(term.x()) || !std::isfinite(term.y())) term = push * (o.p(j) / d);
      v -= term;
      safety_active = true;
    }
  }
  out.safety_active = safety_active;
  if (target_in_n) {
    const double toward = v.dot(u_t);
    if (toward > 0.0) v -= toward * u_t;  // never close on a target inside d_min
  }
  out.speed_limited = clip_speed(v, prm.v_max);
  out.v_d = v;

  // Heading: face Psi unless a tracked UAV within heading_radius would fall in the blind spot.
  if (!heading) {
    out.heading = psi;  // NaN
    return;
  }
  // The common case first: every such bearing b clears the rear of Psi by half the blind spot
  // + margin + 1e-6 (the angle-free form of blind_spot_core's own shortcut): heading = Psi.
  // Only otherwise are the angles of the bearings computed and searched.
  const double heading_radius = prm.heading_radius;
  const bool goal_tracked = goal_is_target && goal_bearing_ok && r_t <= heading_radius;
  if (ws.clear_usable) {
    const double cos_clear = ws.cos_clear;
    bool clear = !goal_tracked || -Vec2(goal_rel / r_t).dot(u_psi) <= cos_clear;
    for (std::size_t j = 0; j < m && clear; ++j) {
      const double d = dist[j];
      if (d > kTinyDistance && d <= heading_radius) clear = -u_all[j].dot(u_psi) <= cos_clear;
    }
    if (clear) {
      out.heading = wrap(psi);
      return;
    }
  }
  std::vector<double>& bearings = ws.bearings;
  bearings.clear();
  for (std::size_t j = 0; j < m; ++j) {
    const double d = dist[j];
    if (d > kTinyDistance && d <= heading_radius) {
      if (phi_all == nullptr) {
        bearings.push_back(bearing(o.p(j)));
        continue;
      }
      if (std::isnan(phi_all[j])) phi_all[j] = bearing(o.p(j));
      bearings.push_back(phi_all[j]);
    }
  }
  if (goal_tracked) bearings.push_back(bearing(goal_rel));
  out.heading = blind_spot_core(psi, bearings, prm.fov_deg, prm.blind_margin_deg, ws);
}

}  // namespace

void flocking_command_unchecked(const FlockingParams& prm,
                                const std::vector<NeighbourEstimate>& obs, const Vec2& goal_rel,
                                bool goal_is_target, FlockingWorkspace& ws, FlockingOutput& out,
                                unsigned flags) {
  if ((flags & kFlockingGeometryGiven) == 0u) flocking_geometry(prm, obs, ws);
  const ListAccess o{obs.data()};
  if (flags == 0u) {  // the onboard stack's controller: its own instantiation
    law_cosines(prm, ws, 0u);
    law_core<ListAccess, 0u>(prm, obs.size(), o, ws.dist.data(), ws.u.data(), ws.trusted.data(),
                             ws.phi.data(), goal_rel, goal_is_target, ws, out, flags);
  } else {
    law_cosines(prm, ws, flags);
    law_core(prm, obs.size(), o, ws.dist.data(), ws.u.data(), ws.trusted.data(), ws.phi.data(),
             goal_rel, goal_is_target, ws, out, flags);
  }
}

void flocking_command_unchecked(const FlockingParams& prm, const FlockingObsArrays& obs,
                                const Vec2& goal_rel, bool goal_is_target, FlockingWorkspace& ws,
                                FlockingOutput& out, unsigned flags) {
  flags &= ~kFlockingGeometryGiven;  // implied here
  const ArrayAccess o{obs.p, obs.v};
  // Algorithm 1's two combinations get their own instantiation (see law_core's kFixed).
  constexpr unsigned kView = kFlockingNoHeading | kFlockingCommandOnly;
  constexpr unsigned kViewGiven = kView | kFlockingSelectionGiven;
  if (flags == kViewGiven) {
    law_cosines(prm, ws, kViewGiven);
    law_core<ArrayAccess, kViewGiven>(prm, obs.size, o, obs.dist, obs.u, obs.trusted, nullptr,
                                      goal_rel, goal_is_target, ws, out, flags);
  } else if (flags == kView) {
    law_cosines(prm, ws, kView);
    law_core<ArrayAccess, kView>(prm, obs.size, o, obs.dist, obs.u, obs.trusted, nullptr, goal_rel,
                                 goal_is_target, ws, out, flags);
  } else {
    law_cosines(prm, ws, flags);
    law_core(prm, obs.size, o, obs.dist, obs.u, obs.trusted, nullptr, goal_rel, goal_is_target, ws,
             out, flags);
  }
}

FlockingOutput flocking_command(const FlockingParams& prm,
                                const std::vector<NeighbourEstimate>& obs, const Vec2& goal_rel,
                                bool goal_is_target) {
  prm.validate();
  return flocking_command_prevalidated(prm, obs, goal_rel, goal_is_target);
}

FlockingOutput flocking_command_prevalidated(const FlockingParams& prm,
                                             const std::vector<NeighbourEstimate>& obs,
                                             const Vec2& goal_rel, bool goal_is_target) {
  check_magnitude("goal_rel", goal_rel);
  check_obs(obs);
  FlockingOutput out;
  with_workspace([&](FlockingWorkspace& ws) {
    flocking_command_unchecked(prm, obs, goal_rel, goal_is_target, ws, out);
  });
  return out;
}

Vec2 limit_acceleration(const FlockingParams& prm, const Vec2& v_prev, const Vec2& v_new,
                        double dt) {
  check_magnitude("v_prev", v_prev);
  check_magnitude("v_new", v_new);
  check_nonnegative("dt", dt);
  check_positive("a_max", prm.a_max);
  return limit_acceleration_unchecked(prm, v_prev, v_new, dt);
}

}  // namespace swarmfly
