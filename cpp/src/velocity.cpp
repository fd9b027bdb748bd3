#include "swarmfly/velocity.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "swarmfly/check.hpp"

namespace swarmfly {

void VelocityEstimatorParams::validate() const {
  flocking.validate();
  check_finite("q1", q1);
  check_finite("q2", q2);
  if (!(q1 >= 0.0 && q1 < 1.0)) fail("q1", "must lie in [0, 1) (a stable eq:ve), got " + fmt(q1));
  if (!(q2 > 0.0)) fail("q2", "must be > 0, got " + fmt(q2));
  check_positive("dt_model", dt_model);
  if (focal_rule != FocalRule::Paper && focal_rule != FocalRule::Candidate)
    fail("focal_rule", "must be Paper (0) or Candidate (1)");
  // eq:ve's DC gain q2 / (1 - q1) is 1 for a velocity that follows its command; at most 10
  // (q2 = 1e300 sent the estimates to inf).
  if (!(q2 <= 10.0 * (1.0 - q1)))
    fail("q2", "must be <= 10 (1 - q1) = " + fmt(10.0 * (1.0 - q1)) +
                   " (a DC gain q2 / (1 - q1) of at most 10), got " + fmt(q2));
  check_period("dt_model", dt_model);
  check_sigma("model_sigma", model_sigma);
  // Without it the covariance of eq:ve decays as q1^(2k) to a subnormal R that the bank
  // refuses (model_sigma = 0 had reached R = 1e-323 I after 4000 steps).
  if (!(model_sigma >= kModelSigmaMin))
    fail("model_sigma",
         "must be >= 1e-9 m/s (the error of the homogeneity assumption keeps eq:ve's "
         "covariance from decaying to zero), got " +
             fmt(model_sigma));
  check_sigma("initial_sigma", initial_sigma);
  check_period("max_gap", max_gap);
}

namespace {

// tf_to_nb: an entry of O^f (relative to f) re-expressed relative to oUAV i. Frames are
// parallel (magnetometer headings), so the transformation is a translation.
NeighbourEstimate relative_to(const NeighbourEstimate& j, const NeighbourEstimate& i) {
  NeighbourEstimate r = j;
  r.p = j.p - i.p;
  r.v = j.v - i.v;
  return r;
}

// f itself seen from i: position [0 0] of f's frame moved to i, velocity 0 - v_i (rel.).
// Its uncertainty is that of i's position in f's model.
NeighbourEstimate focal_seen_from(const NeighbourEstimate& i, std::int64_t self_id) {
  NeighbourEstimate r;
  r.id = self_id;
  r.p = -i.p;
  r.v = -i.v;
  r.p_cov = i.p_cov;
  return r;
}

bool contains(const std::vector<int>& v, int x) {
  return std::find(v.begin(), v.end(), x) != v.end();
}

// Square root of a 2x2 covariance for the divided differences (zero stays zero).
Mat2 sqrt_cov(const Mat2& P) {
  const Eigen::LLT<Mat2> llt(P);
  if (llt.info() == Eigen::Success) return llt.matrixL();
  return Mat2::Zero();
}

}  // namespace

std::vector<NeighbourEstimate> VelocityEstimator::neighbourhood_of(
    const VelocityEstimatorParams& params, const std::vector<NeighbourEstimate>& obs,
    const std::vector<int>& focal_neighbourhood, std::size_t i, const Vec2& /*v_self*/) {
  if (i >= obs.size())  // desired_velocity's too: obs[i] had been read out of bounds
    throw std::out_of_range("i: " + std::to_string(i) + " is not an index of obs (size " +
                            std::to_string(obs.size()) + ")");
  const NeighbourEstimate& oi = obs[i];
  // get_nbhd: candidates O^f \ {i} seen from i (and f itself under FocalRule::Candidate).
  std::vector<NeighbourEstimate> cand;
  cand.reserve(obs.size() + 1);
  for (std::size_t j = 0; j < obs.size(); ++j)
    if (j != i) cand.push_back(relative_to(obs[j], oi));
  const bool mutual = contains(focal_neighbourhood, static_cast<int>(i));
  if (params.focal_rule == FocalRule::Candidate)
    cand.push_back(focal_seen_from(oi, params.self_id));
  const std::vector<int> sel = select_neighbours(params.flocking, cand);
  std::vector<NeighbourEstimate> nb;
  nb.reserve(sel.size() + 1);
  for (int s : sel) nb.push_back(cand[static_cast<std::size_t>(s)]);
  // The paper's rule: f joins N^i iff i is in N^f.
  if (params.focal_rule == FocalRule::Paper && mutual)
    nb.push_back(focal_seen_from(oi, params.self_id));
  return nb;
}

Vec2 VelocityEstimator::desired_velocity(const VelocityEstimatorParams& params,
                                         const std::vector<NeighbourEstimate>& obs,
                                         const std::vector<int>& focal_neighbourhood, std::size_t i,
                                         const Vec2& v_self, const Vec2& goal_rel,
                                         bool goal_is_target, bool* focal_added,
                                         int* n_neighbourhood) {
  const std::vector<NeighbourEstimate> nb =
      neighbourhood_of(params, obs, focal_neighbourhood, i, v_self);
  const Vec2 goal_i = goal_rel - obs[i].p;  // tf_to_nb(r^f_t, i)
  const FlockingOutput out = flocking_command(params.flocking, nb, goal_i, goal_is_target);
  if (focal_added) {
    *focal_added = false;
    for (int s : out.selected)
      if (nb[static_cast<std::size_t>(s)].id == params.self_id) *focal_added = true;
  }
  if (n_neighbourhood) *n_neighbourhood = static_cast<int>(out.selected.size());
  return out.v_d;
}

void VelocityEstimator::pair_geometry(const std::vector<NeighbourEstimate>& obs) {
  // p_j - p_i and v_j - v_i for every ordered pair, with |p_j - p_i| and its unit vector, as
  // relative_to and flocking_geometry give them. The j -> i entry is the negated i -> j one:
  // IEEE subtraction, negation and division are sign-symmetric, so -(p_j - p_i) IS p_i - p_j,
  // its norm the same and -(u) its unit vector, bit for bit: half the square roots and
  // divisions. Column n: f seen from i as focal_seen_from gives it, its geometry from N^f's
  // (|-p_i| = |p_i|, and the unit vector of -p_i is -(p_i / |p_i|)).
  Scratch& sc = scratch_;
  const FlockingWorkspace& fw = sc.focal_ws;
  const std::size_t n = obs.size(), s = n + 1;
  if (sc.pair_p.size() < n * s) {
    sc.pair_p.resize(n * s);
    sc.pair_v.resize(n * s);
    sc.pair_u.resize(n * s);
    sc.pair_d.resize(n * s);
  }
  Vec2* pp = sc.pair_p.data();
  Vec2* pv = sc.pair_v.data();
  Vec2* pu = sc.pair_u.data();
  double* pd = sc.pair_d.data();
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t in = i * s + n;
    // The diagonal: distance 0 is all the selection reads of an entry it drops by distance.
    pd[i * s + i] = 0.0;
    pp[in] = -obs[i].p;
    pv[in] = -obs[i].v;
    pd[in] = fw.dist[i];
    pu[in] = fw.dist[i] > 1e-9 ? Vec2(-fw.u[i]) : Vec2::Zero();
    for (std::size_t j = i + 1; j < n; ++j) {
      const Vec2 p = obs[j].p - obs[i].p;
      const Vec2 v = obs[j].v - obs[i].v;
      const double d = p.norm();
      const bool ok = d > 1e-9;
      const std::size_t ij = i * s + j, ji = j * s + i;
      pp[ij] = p;
      pp[ji] = -p;
      pv[ij] = v;
      pv[ji] = -v;
      pd[ij] = d;
      pd[ji] = d;
      const Vec2 u = ok ? Vec2(p / d) : Vec2::Zero();
      pu[ij] = u;
      pu[ji] = ok ? Vec2(-u) : Vec2::Zero();
    }
  }
  sc.trow.resize(s);
  // Through plain pointers: a store of an unsigned char may alias anything, so indexing the
  // vectors would reload both data pointers on every entry.
  unsigned char* tr = sc.trow.data();
  const unsigned char* ft = fw.trusted.data();
  for (std::size_t j = 0; j < n; ++j) tr[j] = ft[j];
}

void VelocityEstimator::law_of(const std::vector<NeighbourEstimate>& obs, std::size_t i,
                               const Vec2& goal_i, bool goal_is_target) {
  // neighbourhood_of + flocking_command as desired_velocity, unchecked (params_ validated at
  // construction, obs by check_inputs or the caller of step_unchecked) and on the scratch
  // buffers, the relative states and their geometry read from pair_geometry's table (no
  // NeighbourEstimate is built: the selection and the law read positions, velocities and
  // the geometry only, the very values relative_to and flocking_geometry would give).
  Scratch& sc = scratch_;
  const FlockingParams& fp = params_.flocking;
  const std::size_t n = obs.size(), s = n + 1, row = i * s;
  // get_nbhd: the candidates O^f \ {i} seen from i (and f itself under FocalRule::Candidate)
  // are row i: i's own entry (distance 0) is dropped by the selection's distance filter
  // before anything else reads it, so the others are judged in the same order as in the list
  // without it, f last. The trust test depends on p_cov only, which each entry keeps from
  // obs (f: that of i), so it is N^f's (sc.focal_ws). The bearings are never needed: the law
  // runs without the heading.
  const bool candidate_rule = params_.focal_rule == FocalRule::Candidate;
  const unsigned char f_trusted = sc.focal_ws.trusted[i];
  unsigned char* trow = sc.trow.data();
  trow[n] = f_trusted;
  const Vec2* rp = sc.pair_p.data() + row;
  const Vec2* rv = sc.pair_v.data() + row;
  const Vec2* ru = sc.pair_u.data() + row;
  const double* rd = sc.pair_d.data() + row;
  const FlockingObsArrays cand{candidate_rule ? n + 1 : n, rp, rv, rd, ru, trow};
  select_neighbours_unchecked(fp, cand, sc.sel_ws, sc.sel);
  // N^i with its geometry gathered from the row (the selected entries are the candidates'
  // very values).
  const std::size_t m = sc.sel.size();
  const bool add_focal =
      params_.focal_rule == FocalRule::Paper && contains(sc.nf, static_cast<int>(i));
  const std::size_t nn = m + (add_focal ? 1 : 0);
  if (sc.nb_p.size() < nn) {
    sc.nb_p.resize(nn);
    sc.nb_v.resize(nn);
    sc.nb_u.resize(nn);
    sc.nb_d.resize(nn);
    sc.nb_t.resize(nn);
  }
  Vec2* np = sc.nb_p.data();
  Vec2* nv = sc.nb_v.data();
  Vec2* nu = sc.nb_u.data();
  double* nd = sc.nb_d.data();
  unsigned char* nt = sc.nb_t.data();
  // Whether two of N^i's distances tie (relative 1e-9, the selection's tie rule), found as
  // they are gathered (in increasing order: only neighbours can tie first). Locals and plain
  // pointers throughout: the unsigned char stores (nt) may alias anything, so a member or a
  // vector read inside the loop would be reloaded after each of them.
  const int* sel = sc.sel.data();
  int nb_focal = -1;
  bool ties = false;
  double d_prev = 0.0;
  for (std::size_t k = 0; k < m; ++k) {
    const int c = sel[k];
    const std::size_t cs = static_cast<std::size_t>(c);
    const double d = rd[cs];
    np[k] = rp[cs];
    nv[k] = rv[cs];
    nu[k] = ru[cs];
    nd[k] = d;
    if (k > 0) ties |= distances_tie(d_prev, d);
    d_prev = d;
    nt[k] = trow[cs];
    if (cs == n) nb_focal = static_cast<int>(k);
  }
  // The paper's rule: f joins N^i iff i is in N^f.
  if (add_focal) {
    np[m] = rp[n];
    nv[m] = rv[n];
    nu[m] = ru[n];
    nd[m] = rd[n];
    nt[m] = f_trusted;
    nb_focal = static_cast<int>(m);
  }
  sc.nb_focal = nb_focal;
  if (params_.spread_covariance) {
    // The divided differences perturb N^i as a NeighbourEstimate list (ids and p_cov too).
    // Entry k came from column sel[k] of the row, f (added) from column n.
    std::vector<NeighbourEstimate>& nb = sc.nb;
    nb.resize(nn);
    for (std::size_t k = 0; k < nn; ++k) {
      const std::size_t c = k < m ? static_cast<std::size_t>(sel[k]) : n;
      nb[k].id = c == n ? params_.self_id : obs[c].id;
      nb[k].p = np[k];
      nb[k].v = nv[k];
      nb[k].p_cov = obs[c == n ? i : c].p_cov;
    }
  }
  // The law re-selects N from N^i. Without f added that returns N^i itself whenever no two
  // of its distances tie (relative 1e-9, the selection's tie rule): every entry passed the
  // filters and the Gabriel test against a superset, and, each in a group of its own, is
  // checked against the same nearer entries as in the selection that took it. Then skip it.
  // With f added, reselect_with_focal derives the selection the same way (or declines).
  // focal_sel: whether the law's N^i holds f, when known without a scan (-1: scan it).
  unsigned flags = kFlockingNoHeading | kFlockingCommandOnly;  // only v_d^i and N^i are used
  sc.focal_sel = -1;
  if (!ties && !add_focal) {
    // 0..m-1 written over the entries the vector has, the rest appended (no clear and a
    // push_back with its capacity test per entry).
    std::vector<int>& all = sc.fo.selected;
    const std::size_t keep = std::min(all.size(), m);
    int* a = all.data();
    for (std::size_t k = 0; k < keep; ++k) a[k] = static_cast<int>(k);
    if (all.size() > m) all.resize(m);
    for (std::size_t k = keep; k < m; ++k) all.push_back(static_cast<int>(k));
    flags |= kFlockingSelectionGiven;
    sc.focal_sel = sc.nb_focal >= 0 ? 1 : 0;  // every entry is selected
  } else if (!ties && reselect_with_focal(m)) {
    flags |= kFlockingSelectionGiven;
  }
  const FlockingObsArrays nbv{nn, np, nv, nd, nu, nt};
  flocking_command_unchecked(fp, nbv, goal_i, goal_is_target, sc.law_ws, sc.fo, flags);
}

bool VelocityEstimator::reselect_with_focal(std::size_t m) {
  // The law's selection on nb = N^i (entries 0..m-1, in increasing distance, no two tied)
  // plus f (entry m), derived from what the selection of N^i already proved, when no two
  // distances of nb tie (else false: the law re-runs the selection). Each step of select_core
  // on nb, given that N^i was selected from a superset of itself by the same rule on the very
  // same distances, bearings and trust flags:
  //  - filters: every entry of N^i passed them; f is tested.
  //  - order: by distance, f at the rank of its distance (no ties: a strict order).
  //  - Gabriel: an entry of N^i was tested against every nearer candidate of the superset, so
  //    only f can block it (when f is nearer); f is tested against the nearer entries of N^i.
  //  - greedy separation: an entry of N^i was not within min_sep of any nearer entry of N^i
  //    (all were taken), so only f, when nearer and taken, can drop it; f is tested against
  //    the nearer entries taken; at most k are taken.
  // The booleans are the same expressions on the same values as select_core's, bit for bit.
  Scratch& sc = scratch_;
  const FlockingParams& fp = params_.flocking;
  const Vec2* np = sc.nb_p.data();
  const Vec2* nu = sc.nb_u.data();
  const double* nd = sc.nb_d.data();
  const double df = nd[m];
  const bool f_in = df > 1e-9 && df <= fp.perception_radius && sc.nb_t[m] != 0;
  std::size_t r = m;  // f's rank among the entries of N^i
  if (f_in) {
    r = 0;
    while (r < m && nd[r] <= df) ++r;
    if ((r > 0 && distances_tie(nd[r - 1], df)) || (r < m && distances_tie(df, nd[r])))
      return false;
  }
  const bool gabriel = fp.gabriel && m + (f_in ? 1 : 0) > 1;
  const bool separate = fp.min_angular_separation_deg > 0.0;
  const double cos_sep = sc.sel_ws.cos_sep;  // cache_cosines ran on sel_ws for these params
  const Vec2& pf = np[m];
  const Vec2& uf = nu[m];
  // Built in a grow-only buffer with a local count (no push_back with its capacity test and
  // size reload per entry), then copied into fo.selected. The entries taken in order are 0,
  // 1, ... up to f's rank, then f (index m) and the farther ones that pass, so `taken` is
  // also the next nearer index while k < r.
  if (sc.resel.size() < m + 1) sc.resel.resize(m + 1);
  int* buf = sc.resel.data();
  const std::size_t k_max = static_cast<std::size_t>(fp.k_neighbours);
  std::size_t taken = 0;
  bool f_taken = false;
  // The nearer entries (rank < r) first: f cannot block or drop them.
  const std::size_t nearer = std::min(r, k_max);
  for (; taken < nearer; ++taken) buf[taken] = static_cast<int>(taken);
  if (f_in && taken < k_max) {
    bool drop = false;
    if (gabriel) {
      const double tol = -1e-9 * pf.squaredNorm();
      for (std::size_t k = 0; k < r; ++k) drop |= np[k].dot(np[k] - pf) < tol;
    }
    // Against the nearer ones taken (0 .. taken - 1).
    if (!drop && separate)
      for (std::size_t k = 0; k < taken; ++k) drop |= nu[k].dot(uf) > cos_sep;
    if (!drop) {
      buf[taken++] = static_cast<int>(m);
      f_taken = true;
    }
  }
  sc.focal_sel = f_taken ? 1 : 0;  // f is entry m (nb_focal): selected iff taken here
  for (std::size_t k = r; k < m && taken < k_max; ++k) {
    const Vec2& pk = np[k];
    if (f_in && gabriel && pf.dot(pf - pk) < -1e-9 * pk.squaredNorm()) continue;
    if (f_taken && separate && uf.dot(nu[k]) > cos_sep) continue;
    buf[taken++] = static_cast<int>(k);
  }
  // Into fo.selected: the elements it has overwritten, a surplus cut, the tail appended.
  std::vector<int>& out = sc.fo.selected;
  const std::size_t keep = std::min(out.size(), taken);
  int* o = out.data();
  for (std::size_t k = 0; k < keep; ++k) o[k] = buf[k];
  if (out.size() > taken) out.resize(taken);
  for (std::size_t k = keep; k < taken; ++k) out.push_back(buf[k]);
  return true;
}

void VelocityEstimator::coefficients(double dt, double& a, double& b) {
  // The eq:ve coefficients for a step of length dt (same continuous first-order model).
  const VelocityEstimatorParams& p = params_;
  if (std::abs(dt - p.dt_model) <= 1e-12 * p.dt_model) {
    a = p.q1;
    b = p.q2;
    return;
  }
  if (dt != coef_dt_) {
    const double gain = p.q2 / (1.0 - p.q1);
    coef_a_ = std::pow(p.q1, dt / p.dt_model);
    coef_b_ = gain * (1.0 - coef_a_);
    coef_dt_ = dt;
  }
  a = coef_a_;
  b = coef_b_;
}

VelocityEstimator::VelocityEstimator(const VelocityEstimatorParams& params)
    : params_(params),
      time_(-std::numeric_limits<double>::infinity()),
      t_start_(std::numeric_limits<double>::quiet_NaN()) {
  params_.validate();
}

std::vector<std::int64_t> VelocityEstimator::ids() const {
  std::vector<std::int64_t> out;
  out.reserve(states_.size());
  for (const State& s : states_) out.push_back(s.id);
  return out;
}

void VelocityEstimator::reset() {
  states_.clear();
  time_ = -std::numeric_limits<double>::infinity();
  t_start_ = std::numeric_limits<double>::quiet_NaN();
}

void VelocityEstimator::check_inputs(double t, const std::vector<NeighbourEstimate>& obs,
                                     const Vec2& v_self, const Vec2& goal_rel,
                                     const std::vector<Mat2>* v_cov) const {
  check_time_stamp("t", t);
  if (t < time_) fail("t", "must not decrease: got " + fmt(t) + " after " + fmt(time_));
  check_magnitude("v_self", v_self);
  check_magnitude("goal_rel", goal_rel);
  if (v_cov && v_cov->size() != obs.size())
    fail("v_cov", "must have one entry per obs (" + std::to_string(obs.size()) + "), got " +
                      std::to_string(v_cov->size()));
  for (std::size_t j = 0; j < obs.size(); ++j) {
    // The field name is built only on failure: this runs every period.
    auto f = [j](const char* what) { return "obs[" + std::to_string(j) + "]" + what; };
    if (obs[j].id == params_.self_id)
      fail(f(".id"), "equals self_id " + std::to_string(params_.self_id));
    for (std::size_t k = 0; k < j; ++k)
      if (obs[k].id == obs[j].id) fail(f(".id"), "duplicate id " + std::to_string(obs[j].id));
    if (!within_magnitude(obs[j].p.x()) || !within_magnitude(obs[j].p.y()))
      check_magnitude(f(".p").c_str(), obs[j].p);
    if (!within_magnitude(obs[j].v.x()) || !within_magnitude(obs[j].v.y()))
      check_magnitude(f(".v").c_str(), obs[j].v);
    // The control law's own rule (check_obs), since step runs the law unchecked.
    if (psd2_fault(obs[j].p_cov))
      fail(f(".p_cov"), "must be finite, symmetric and positive semi-definite");
    if (v_cov) {
      const Mat2& cv = (*v_cov)[j];
      // check_covariance2 formats its field name: call it only when the matrix looks bad.
      // within_magnitude: a finite 1e160 overflowed the determinant to inf, which is > 0.
      if (!within_magnitude(cv(0, 0)) || !within_magnitude(cv(0, 1)) ||
          !within_magnitude(cv(1, 0)) || !within_magnitude(cv(1, 1)) || cv(0, 0) <= 0.0 ||
          cv(1, 1) <= 0.0 || cv(0, 1) != cv(1, 0) ||
          det2_kept(cv(0, 0), cv(0, 1), cv(1, 0), cv(1, 1)) <= 0.0)
        check_covariance2(("v_cov[" + std::to_string(j) + "]").c_str(), cv);
    }
  }
}

std::vector<VelocityMeasurement> VelocityEstimator::step(double t,
                                                         const std::vector<NeighbourEstimate>& obs,
                                                         const Vec2& v_self, const Vec2& goal_rel,
                                                         bool goal_is_target,
                                                         const std::vector<Mat2>* v_cov) {
  check_inputs(t, obs, v_self, goal_rel, v_cov);
  return step_unchecked(t, obs, v_self, goal_rel, goal_is_target, v_cov);
}

const std::vector<VelocityMeasurement>& VelocityEstimator::step_unchecked(
    double t, const std::vector<NeighbourEstimate>& obs, const Vec2& v_self, const Vec2& goal_rel,
    bool goal_is_target, const std::vector<Mat2>* v_cov) {
  // N^f: the focal UAV's own neighbourhood, by the same rule its controller uses.
  Scratch& sc = scratch_;
  if (std::isnan(t_start_)) t_start_ = t;
  select_neighbours_unchecked(params_.flocking, obs, sc.focal_ws, sc.nf);
  pair_geometry(obs);
  const Mat2 model_cov = Mat2::Identity() * (params_.model_sigma * params_.model_sigma);
  // max_gap with the rounding of stamps built by adding periods (a gap of 5 periods of 0.1 s
  // had come out above 0.5 s in most cases), as the bank's lag bound.
  const double max_gap = stamp_bound(params_.max_gap, t);

  std::vector<State>& next = sc.next;
  next.clear();
  // One measurement per obs entry, every field written below: resized, not cleared (resize
  // value-initialises only entries beyond the last step's count).
  std::vector<VelocityMeasurement>& out = sc.out;
  out.resize(obs.size());
  // The state of obs[i] is found by a forward walk over states_ (sorted by id) while the ids
  // increase (the bank's order), else by a binary search: either gives lower_bound.
  std::size_t cursor = 0;
  std::int64_t prev_id = std::numeric_limits<std::int64_t>::min();
  bool increasing = true;  // next is then built sorted by id
  for (std::size_t i = 0; i < obs.size(); ++i) {
    // The measurement and the state are written in place (every field below; no copy of a
    // local into the vectors). next is not states_, so `it` below stays valid.
    VelocityMeasurement& m = out[i];
    m.id = obs[i].id;
    // get_nbhd + tf_to_nb once; estimate_desired_velocity on it.
    const Vec2 goal_i = goal_rel - obs[i].p;  // tf_to_nb(r^f_t, i)
    law_of(obs, i, goal_i, goal_is_target);
    const std::vector<NeighbourEstimate>& nb = sc.nb;  // spread_covariance only
    const FlockingOutput& fo = sc.fo;
    Vec2 vd = fo.v_d;
    m.focal_added = sc.focal_sel > 0;
    if (sc.focal_sel < 0 && sc.nb_focal >= 0)
      for (int sidx : fo.selected) m.focal_added |= sidx == sc.nb_focal;
    m.n_neighbourhood = static_cast<int>(fo.selected.size());

    // Covariance of v_d^i: first-order divided differences over the position uncertainty
    // of i (which moves every entry of N^i and the goal, seen from i) and of every other
    // UAV of N^i, linearised around the estimated N^i (f's own position is the origin:
    // exact; its entry moves with p_i).
    Mat2 Pd = model_cov;
    if (params_.spread_covariance) {
      std::vector<NeighbourEstimate>& pert = sc.pert;
      pert = nb;
      auto spread = [&](const Vec2& dp_all, std::size_t j, const Vec2& dp_j) {
        for (std::size_t k = 0; k < nb.size(); ++k) pert[k].p = nb[k].p + dp_all;
        if (j < nb.size()) pert[j].p += dp_j;
        flocking_command_unchecked(params_.flocking, pert, goal_i + dp_all, goal_is_target,
                                   sc.law_ws, sc.fo_pert, kFlockingNoHeading);
        return sc.fo_pert.v_d;
      };
      const Mat2 Si = sqrt_cov(obs[i].p_cov);
      const std::size_t none = nb.size();
      for (int c = 0; c < 2; ++c) {
        if (Si.col(c).isZero()) continue;
        // i displaced by +s: everything seen from i moves by -s.
        const Vec2 d =
            0.5 * (spread(-Si.col(c), none, Vec2::Zero()) - spread(Si.col(c), none, Vec2::Zero()));
        Pd += d * d.transpose();
      }
      for (std::size_t j = 0; j < nb.size(); ++j) {
        if (nb[j].id == params_.self_id) continue;
        const Mat2 Sj = sqrt_cov(nb[j].p_cov);
        for (int c = 0; c < 2; ++c) {
          if (Sj.col(c).isZero()) continue;
          const Vec2 d =
              0.5 * (spread(Vec2::Zero(), j, Sj.col(c)) - spread(Vec2::Zero(), j, -Sj.col(c)));
          Pd += d * d.transpose();
        }
      }
    }

    // The eq:ve state of i: continue it, or (re)start it from the bank's estimate.
    // eq:ve's v_d(k+1) is the command in force during (k, k+1], which i computed at sample
    // k: the state is advanced with the command estimated at the previous step, so that the
    // output is i's velocity at t (a measurement stamped t, not a prediction of t + dt).
    if (prev_id < m.id) {
      while (cursor < states_.size() && states_[cursor].id < m.id) ++cursor;
    } else {
      increasing = false;
      cursor = static_cast<std::size_t>(
          std::lower_bound(states_.begin(), states_.end(), m.id,
                           [](const State& x, std::int64_t id) { return x.id < id; }) -
          states_.begin());
    }
    prev_id = m.id;
    const State* it = cursor < states_.size() ? &states_[cursor] : nullptr;
    const bool have = it != nullptr && it->id == m.id && t - it->t <= max_gap;
    State& s = next.emplace_back();
    s.id = m.id;
    s.t = t;
    if (have) {
      const double dt = t - it->t;
      double a = 1.0, b = 0.0;
      // coefficients' common case inline (the step at dt_model: q1, q2 as they are).
      if (dt > 0.0) {
        if (std::abs(dt - params_.dt_model) <= 1e-12 * params_.dt_model) {
          a = params_.q1;
          b = params_.q2;
        } else {
          coefficients(dt, a, b);
        }
      }
      const double gain = params_.q2 / (1.0 - params_.q1);
      s.v_e = a * it->v_e + b * it->v_d;
      // v_d^i errors persist over many periods (a hidden neighbour stays hidden), so they
      // are treated as fully correlated in time: the covariance is the exponential average
      // of gain^2 P_d. The white-noise recursion a^2 P + b^2 P_d would understate it by
      // (1 + q1) / (1 - q1), a factor 10 at q1 = 0.82.
      s.P = a * it->P + (1.0 - a) * (gain * gain) * it->Pd;
      // The command i applies from now on: its own acceleration limit from its last one.
      if (params_.limit_acceleration && dt > 0.0)
        vd = limit_acceleration_unchecked(params_.flocking, it->v_d, vd, dt);
      m.restarted = false;
    } else {
      s.v_e = obs[i].v + v_self;  // the bank's (relative) estimate made absolute
      s.P = v_cov ? (*v_cov)[i]
                  : Mat2(Mat2::Identity() * (params_.initial_sigma * params_.initial_sigma));
      // i's last command is unknown. The swarm started with f (its stacks all at once, from
      // the velocities the bank's tracks begin with, hover: the tracks' initial velocity
      // 0), each stack limiting its first command from its velocity: so i's command is
      // within a_max (t - t_start + dt_model) of that velocity, held to v_max as the stacks
      // hold it (derived around i's starting velocity, which the bank's is for a track born
      // since the start; around a followed track's current velocity, a heuristic). At f's
      // start that is i's own first limit, exact when the bank's velocity is and the period
      // is dt_model (unlimited, the first estimated commands of a flight from rest had run
      // ahead of the UAVs' own by up to 5 m/s); from 2 v_max / a_max after it the bound is
      // wider than any change of command and the restart takes the law's command as the
      // paper's Algorithm 1 does (an oUAV met in flight: limited from its track's initial
      // velocity over one period, its estimate had ramped up from 0).
      if (params_.limit_acceleration) {
        Vec2 v0 = s.v_e;
        clip_speed(v0, params_.flocking.v_max);
        vd = limit_acceleration_unchecked(params_.flocking, v0, vd,
                                          (t - t_start_) + params_.dt_model);
      }
      m.restarted = true;
    }
    s.Pd = Pd;
    s.v_d = vd;
    m.v = s.v_e;
    m.R = 0.5 * (s.P + s.P.transpose());
    m.v_d = vd;
  }
  const auto by_id = [](const State& x, const State& y) { return x.id < y.id; };
  if (!increasing) std::sort(next.begin(), next.end(), by_id);
  // States of oUAVs absent this step survive up to max_gap (a track may flicker). Both lists
  // are sorted by id (ids unique): one merge walk finds the absent ones.
  const std::size_t n_present = next.size();
  bool survivors = false;
  std::size_t k = 0;
  for (const State& s : states_) {
    while (k < n_present && next[k].id < s.id) ++k;
    if (t - s.t <= max_gap && !(k < n_present && next[k].id == s.id)) {
      next.push_back(s);
      survivors = true;
    }
  }
  if (survivors) std::sort(next.begin(), next.end(), by_id);
  states_.swap(next);  // the old states' buffer becomes next step's scratch
  time_ = t;
  return out;
}

}  // namespace swarmfly

namespace swarmfly {

VelocityEstimatorBatch::VelocityEstimatorBatch(const VelocityEstimatorParams& params,
                                               std::size_t n_agents)
    : agents_(n_agents, VelocityEstimator(params)) {}

void VelocityEstimatorBatch::reset() {
  for (VelocityEstimator& e : agents_) e.reset();
}

void VelocityEstimatorBatch::step(double t, std::size_t m, const std::int64_t* agent,
                                  const std::int64_t* id, const double* p, const double* v,
                                  const double* p_cov, const double* v_cov, const double* v_self,
                                  const double* goal_rel, const std::uint8_t* goal_is_target,
                                  std::vector<double>& v_out, std::vector<double>& R_out,
                                  std::vector<double>& vd_out, std::vector<std::int32_t>& n_out,
                                  std::vector<std::uint8_t>& flags_out) {
  const std::size_t n = agents_.size();
  std::vector<std::vector<std::size_t>> rows(n);
  for (std::size_t r = 0; r < m; ++r) {
    if (agent[r] < 0 || static_cast<std::size_t>(agent[r]) >= n)
      fail("agent", "row " + std::to_string(r) + " is " + std::to_string(agent[r]) +
                        ", must lie in [0, " + std::to_string(n) + ")");
    rows[static_cast<std::size_t>(agent[r])].push_back(r);
  }
  v_out.assign(2 * m, 0.0);
  R_out.assign(4 * m, 0.0);
  vd_out.assign(2 * m, 0.0);
  n_out.assign(m, 0);
  flags_out.assign(m, 0);
  std::vector<std::vector<NeighbourEstimate>> obs(n);
  std::vector<std::vector<Mat2>> vc(n);
  for (std::size_t a = 0; a < n; ++a) {
    for (std::size_t r : rows[a]) {
      NeighbourEstimate e;
      e.id = id[r];
      e.p = Vec2(p[2 * r], p[2 * r + 1]);
      e.v = Vec2(v[2 * r], v[2 * r + 1]);
      e.p_cov << p_cov[4 * r], p_cov[4 * r + 1], p_cov[4 * r + 2], p_cov[4 * r + 3];
      obs[a].push_back(e);
      if (v_cov) {
        Mat2 c;
        c << v_cov[4 * r], v_cov[4 * r + 1], v_cov[4 * r + 2], v_cov[4 * r + 3];
        vc[a].push_back(c);
      }
    }
  }
  // Check every agent's input before stepping any: a bad row leaves every state unchanged.
  for (std::size_t a = 0; a < n; ++a) {
    try {
      agents_[a].check_inputs(t, obs[a], Vec2(v_self[2 * a], v_self[2 * a + 1]),
                              Vec2(goal_rel[2 * a], goal_rel[2 * a + 1]), v_cov ? &vc[a] : nullptr);
    } catch (const std::invalid_argument& e) {
      // obs[j] in the message is the j-th row of this agent.
      throw std::invalid_argument("agent " + std::to_string(a) + ": " + e.what());
    }
  }
  for (std::size_t a = 0; a < n; ++a) {
    // Checked above: the unchecked step (step() would check again).
    const std::vector<VelocityMeasurement>& res =
        agents_[a].step_unchecked(t, obs[a], Vec2(v_self[2 * a], v_self[2 * a + 1]),
                                  Vec2(goal_rel[2 * a], goal_rel[2 * a + 1]),
                                  goal_is_target[a] != 0, v_cov ? &vc[a] : nullptr);
    for (std::size_t k = 0; k < rows[a].size(); ++k) {
      const std::size_t r = rows[a][k];
      const VelocityMeasurement& mm = res[k];
      v_out[2 * r] = mm.v(0);
      v_out[2 * r + 1] = mm.v(1);
      R_out[4 * r] = mm.R(0, 0);
      R_out[4 * r + 1] = mm.R(0, 1);
      R_out[4 * r + 2] = mm.R(1, 0);
      R_out[4 * r + 3] = mm.R(1, 1);
      vd_out[2 * r] = mm.v_d(0);
      vd_out[2 * r + 1] = mm.v_d(1);
      n_out[r] = mm.n_neighbourhood;
      flags_out[r] = static_cast<std::uint8_t>((mm.focal_added ? 1 : 0) | (mm.restarted ? 2 : 0));
    }
  }
}

}  // namespace swarmfly
