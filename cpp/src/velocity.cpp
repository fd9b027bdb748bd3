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
  check_nonnegative("model_sigma", model_sigma);
  check_positive("initial_sigma", initial_sigma);
  check_positive("max_gap", max_gap);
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

// The eq:ve coefficients for a step of length dt (same continuous first-order model).
void coefficients(const VelocityEstimatorParams& p, double dt, double& a, double& b) {
  if (std::abs(dt - p.dt_model) <= 1e-12 * p.dt_model) {
    a = p.q1;
    b = p.q2;
    return;
  }
  const double gain = p.q2 / (1.0 - p.q1);
  a = std::pow(p.q1, dt / p.dt_model);
  b = gain * (1.0 - a);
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

VelocityEstimator::VelocityEstimator(const VelocityEstimatorParams& params)
    : params_(params), time_(-std::numeric_limits<double>::infinity()) {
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
}

void VelocityEstimator::check_inputs(double t, const std::vector<NeighbourEstimate>& obs,
                                     const Vec2& v_self, const Vec2& goal_rel,
                                     const std::vector<Mat2>* v_cov) const {
  check_finite("t", t);
  if (t < time_) fail("t", "must not decrease: got " + fmt(t) + " after " + fmt(time_));
  check_finite("v_self", v_self);
  check_finite("goal_rel", goal_rel);
  if (v_cov && v_cov->size() != obs.size())
    fail("v_cov", "must have one entry per obs (" + std::to_string(obs.size()) + "), got " +
                      std::to_string(v_cov->size()));
  for (std::size_t j = 0; j < obs.size(); ++j) {
    const std::string f = "obs[" + std::to_string(j) + "]";
    if (obs[j].id == params_.self_id)
      fail(f + ".id", "equals self_id " + std::to_string(params_.self_id));
    for (std::size_t k = 0; k < j; ++k)
      if (obs[k].id == obs[j].id) fail(f + ".id", "duplicate id " + std::to_string(obs[j].id));
    check_finite((f + ".p").c_str(), obs[j].p);
    check_finite((f + ".v").c_str(), obs[j].v);
    const Mat2& c = obs[j].p_cov;
    if (!c.allFinite() ||
        std::abs(c(0, 1) - c(1, 0)) > 1e-9 * std::max(1.0, c.cwiseAbs().maxCoeff()) ||
        c(0, 0) < 0.0 || c(1, 1) < 0.0 ||
        c(0, 0) * c(1, 1) - c(0, 1) * c(1, 0) < -1e-12 * std::max(1.0, c.squaredNorm()))
      fail(f + ".p_cov", "must be finite, symmetric and positive semi-definite");
    if (v_cov) check_covariance2(("v_cov[" + std::to_string(j) + "]").c_str(), (*v_cov)[j]);
  }
}

std::vector<VelocityMeasurement> VelocityEstimator::step(double t,
                                                         const std::vector<NeighbourEstimate>& obs,
                                                         const Vec2& v_self, const Vec2& goal_rel,
                                                         bool goal_is_target,
                                                         const std::vector<Mat2>* v_cov) {
  check_inputs(t, obs, v_self, goal_rel, v_cov);

  // N^f: the focal UAV's own neighbourhood, by the same rule its controller uses.
  const std::vector<int> nf = select_neighbours(params_.flocking, obs);
  const Mat2 model_cov = Mat2::Identity() * (params_.model_sigma * params_.model_sigma);

  std::vector<State> next;
  next.reserve(obs.size());
  std::vector<VelocityMeasurement> out;
  out.reserve(obs.size());
  for (std::size_t i = 0; i < obs.size(); ++i) {
    VelocityMeasurement m;
    m.id = obs[i].id;
    Vec2 vd = desired_velocity(params_, obs, nf, i, v_self, goal_rel, goal_is_target,
                               &m.focal_added, &m.n_neighbourhood);

    // Covariance of v_d^i: first-order divided differences over the position uncertainty
    // of i and of every UAV in N^i (f's own position is the origin: exact).
    Mat2 Pd = model_cov;
    if (params_.spread_covariance) {
      std::vector<NeighbourEstimate> pert = obs;
      const std::vector<NeighbourEstimate> nb = neighbourhood_of(params_, obs, nf, i, v_self);
      std::vector<std::size_t> involved{i};
      for (const NeighbourEstimate& e : nb)
        for (std::size_t j = 0; j < obs.size(); ++j)
          if (obs[j].id == e.id && j != i) involved.push_back(j);
      for (std::size_t j : involved) {
        const Mat2 S = sqrt_cov(obs[j].p_cov);
        for (int c = 0; c < 2; ++c) {
          if (S.col(c).isZero()) continue;
          pert[j].p = obs[j].p + S.col(c);
          const Vec2 vp = desired_velocity(params_, pert, nf, i, v_self, goal_rel, goal_is_target);
          pert[j].p = obs[j].p - S.col(c);
          const Vec2 vm = desired_velocity(params_, pert, nf, i, v_self, goal_rel, goal_is_target);
          pert[j].p = obs[j].p;
          const Vec2 d = 0.5 * (vp - vm);
          Pd += d * d.transpose();
        }
      }
    }

    // The eq:ve state of i: continue it, or (re)start it from the bank's estimate.
    // eq:ve's v_d(k+1) is the command in force during (k, k+1], which i computed at sample
    // k: the state is advanced with the command estimated at the previous step, so that the
    // output is i's velocity at t (a measurement stamped t, not a prediction of t + dt).
    const auto it = std::lower_bound(states_.begin(), states_.end(), m.id,
                                     [](const State& x, std::int64_t id) { return x.id < id; });
    const bool have = it != states_.end() && it->id == m.id && t - it->t <= params_.max_gap;
    State s;
    s.id = m.id;
    s.t = t;
    if (have) {
      const double dt = t - it->t;
      double a = 1.0, b = 0.0;
      if (dt > 0.0) coefficients(params_, dt, a, b);
      const double gain = params_.q2 / (1.0 - params_.q1);
      s.v_e = a * it->v_e + b * it->v_d;
      // v_d^i errors persist over many periods (a hidden neighbour stays hidden), so they
      // are treated as fully correlated in time: the covariance is the exponential average
      // of gain^2 P_d. The white-noise recursion a^2 P + b^2 P_d would understate it by
      // (1 + q1) / (1 - q1), a factor 10 at q1 = 0.82.
      s.P = a * it->P + (1.0 - a) * (gain * gain) * it->Pd;
      // The command i applies from now on: its own acceleration limit from its last one.
      if (params_.limit_acceleration && dt > 0.0)
        vd = limit_acceleration(params_.flocking, it->v_d, vd, dt);
      m.restarted = false;
    } else {
      s.v_e = obs[i].v + v_self;  // the bank's (relative) estimate made absolute
      s.P = v_cov ? (*v_cov)[i]
                  : Mat2(Mat2::Identity() * (params_.initial_sigma * params_.initial_sigma));
      m.restarted = true;
    }
    s.Pd = Pd;
    s.v_d = vd;
    m.v = s.v_e;
    m.R = 0.5 * (s.P + s.P.transpose());
    m.v_d = vd;
    next.push_back(s);
    out.push_back(m);
  }
  std::sort(next.begin(), next.end(), [](const State& x, const State& y) { return x.id < y.id; });
  // States of oUAVs absent this step survive up to max_gap (a track may flicker).
  for (const State& s : states_)
    if (t - s.t <= params_.max_gap &&
        !std::binary_search(next.begin(), next.end(), s,
                            [](const State& x, const State& y) { return x.id < y.id; }))
      next.push_back(s);
  std::sort(next.begin(), next.end(), [](const State& x, const State& y) { return x.id < y.id; });
  states_ = std::move(next);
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
    const std::vector<VelocityMeasurement> res =
        agents_[a].step(t, obs[a], Vec2(v_self[2 * a], v_self[2 * a + 1]),
                        Vec2(goal_rel[2 * a], goal_rel[2 * a + 1]), goal_is_target[a] != 0,
                        v_cov ? &vc[a] : nullptr);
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
