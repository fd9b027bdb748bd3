#include "swarmfly/stack.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <string>
#include <thread>

#include "swarmfly/check.hpp"
#include "swarmfly/flocking.hpp"
#include "swarmfly/fusion.hpp"
#include "swarmfly/mrse.hpp"
#include "swarmfly/velocity.hpp"

namespace swarmfly {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr std::int64_t kTargetId = 0;

std::string row(const char* field, std::size_t i) {
  return std::string(field) + "[" + std::to_string(i) + "]";
}

Mat2 mat2_at(const double* R, std::size_t i) {
  Mat2 m;
  m << R[4 * i], R[4 * i + 1], R[4 * i + 2], R[4 * i + 3];
  return m;
}

Vec2 vec2_at(const double* v, std::size_t i) {
  return Vec2(v[2 * i], v[2 * i + 1]);
}

// Out of line: the validation loops stay small (only the failure builds a message).
[[noreturn]] __attribute__((noinline, cold)) void index_error(const char* field, std::size_t i,
                                                              std::int32_t v, int n) {
  fail(row(field, i),
       "index " + std::to_string(v) + " out of range [0, " + std::to_string(n) + ")");
}

// The full check (which refuses with its message, or passes an R symmetric only within its
// tolerance): only when the fast test below fails (out of line, so that the fast test
// inlines into the validation loops).
__attribute__((noinline, cold)) void cov_row_error(const char* field, const double* R,
                                                   std::size_t i) {
  const std::string name = row(field, i);
  check_covariance2(name.c_str(), mat2_at(R, i));
}

inline void check_cov_row(const char* field, const double* R, std::size_t i) {
  const double* r = R + 4 * i;
  // Fast path for the usual, exactly symmetric R (r[1] == r[2]): it passes the symmetry
  // tolerance, and det2_kept is its determinant. Anything else goes to the full check.
  // within_magnitude: finite and at most 1e150 (beyond, the determinant overflows to inf).
  const bool ok = within_magnitude(r[0]) && within_magnitude(r[1]) && within_magnitude(r[3]) &&
                  r[1] == r[2] && r[0] > 0.0 &&
                  r[0] * r[3] - r[1] * r[2] >= std::numeric_limits<double>::min();
  if (!ok) cov_row_error(field, R, i);
}

/// One sparse row of an agent's period (a UVDAR row or a velocity message) and its stamp.
struct StampedRow {
  double t;
  std::size_t row;
};

/// Stamp order, ties by row (rows are unique within a list, so the order is total and any
/// correct sort gives the same sequence).
inline bool before(const StampedRow& x, const StampedRow& y) {
  return x.t < y.t || (x.t == y.t && x.row < y.row);
}

/// Copy the rows order[lo, hi) with their stamps into out, sorted by before(). Insertion
/// sort: an agent has a handful of rows per period, and its UVDAR rows usually come in
/// stamp order already (one comparison each); std::sort beyond a few dozen rows. Inlined
/// into the agent's step (called twice per agent: the call itself was a third of its cost).
/// order[lo, hi) is increasing (build_index's counting sort is stable), so a row is in
/// place after its predecessor when its stamp is not smaller: before() then needs only the
/// stamps for that test.
__attribute__((always_inline)) inline void sorted_rows(const std::vector<std::size_t>& order,
                                                       std::size_t lo, std::size_t hi,
                                                       const double* stamps,
                                                       std::vector<StampedRow>& out) {
  out.resize(hi - lo);
  StampedRow* r = out.data();
  for (std::size_t k = lo; k < hi; ++k) r[k - lo] = {stamps[order[k]], order[k]};
  const std::size_t n = hi - lo;
  constexpr std::size_t kInsertionSortMax = 32;
  if (n > kInsertionSortMax) {
    std::sort(out.begin(), out.end(), before);
    return;
  }
  for (std::size_t i = 1; i < n; ++i) {
    if (r[i].t >= r[i - 1].t) continue;  // !before(r[i], r[i - 1]): r[i].row > r[i - 1].row
    const StampedRow v = r[i];
    std::size_t j = i;
    do {
      r[j] = r[j - 1];
      --j;
    } while (j > 0 && before(v, r[j - 1]));
    r[j] = v;
  }
}

}  // namespace

/// Per-thread scratch of a step (nothing in it outlives one agent's period): reused across
/// agents and periods, so that a step does not allocate in steady state. One per worker,
/// owned by the stack (no thread_local lookups per agent).
struct StackScratch {
  std::vector<StampedRow> obs_rows, comm_rows;  ///< one agent's rows in stamp order
  std::vector<NeighbourObservation> nb_obs;     ///< the x^U samples of one stamp
  std::vector<NeighbourEstimate> rel;           ///< relative states (track - fused self)
  std::vector<Mat2> v_cov;                      ///< the tracks' velocity covariances
  FlockingWorkspace flocking_ws;
  FlockingOutput fo;
};

void StackParams::validate() const {
  bank.validate();
  target.validate();
  flocking.validate();
  mrse.validate();
  fusion.validate();
  check_positive("imu_sigma", imu_sigma);
  check_positive("comm_velocity_sigma", comm_velocity_sigma);
  velocity_params().validate();
  check_positive("nominal_period", nominal_period);
  check_sigma("imu_sigma", imu_sigma);
  check_sigma("comm_velocity_sigma", comm_velocity_sigma);
  check_period("nominal_period", nominal_period);
}

StackOutputView StackOutput::view() {
  return {v_cmd.data(), heading_cmd.data(), p_est.data(),
          v_est.data(), lam.data(),         n_neighbours.data()};
}

struct AgentState {
  explicit AgentState(const StackParams& p)
      : bank(p.bank),
        target(p.target),
        mrse(p.mrse),
        fusion(p.fusion),
        velest(p.velocity_params()) {}
  NeighbourBank bank;
  NeighbourBank target;  ///< one track (id 0) for a moving target
  EnhancedMrse mrse;
  AdaptiveFusion fusion;
  VelocityEstimator velest;   ///< Algorithm 1 with the eq:ve state of every oUAV
  FusedState fused;           ///< after the last period
  Vec2 v_cmd = Vec2::Zero();  ///< last command (the MRSE input v_d)
  double heading = 0.0;
  double t = 0.0;  ///< end of the last period
  bool started = false;
};

OnboardStack::OnboardStack(int n_worlds, int n_agents, const StackParams& params, bool comm,
                           int threads)
    : n_worlds_(n_worlds), n_agents_(n_agents), params_(params), comm_(comm), threads_(1), t_(0.0) {
  if (n_worlds < 1) fail("n_worlds", "must be >= 1, got " + std::to_string(n_worlds));
  if (n_agents < 1) fail("n_agents", "must be >= 1, got " + std::to_string(n_agents));
  params_.validate();
  // Algorithm 1 names f itself velocity.self_id inside N^i; the tracks' ids are the agents'
  // indices 0..n_agents-1, so self_id must lie outside them.
  if (!comm && params_.velocity_estimator && params_.velocity.self_id >= 0 &&
      params_.velocity.self_id < n_agents)
    fail("velocity.self_id", "must not be an agent index in [0, " + std::to_string(n_agents) +
                                 "), got " + std::to_string(params_.velocity.self_id));
  set_threads(threads);
  const std::size_t total = static_cast<std::size_t>(n_worlds) * n_agents;
  agents_.reserve(total);
  for (std::size_t i = 0; i < total; ++i) agents_.push_back(std::make_unique<AgentState>(params_));
}

OnboardStack::~OnboardStack() = default;
OnboardStack::OnboardStack(OnboardStack&&) noexcept = default;
OnboardStack& OnboardStack::operator=(OnboardStack&&) noexcept = default;

void OnboardStack::set_threads(int threads) {
  if (threads < 1) fail("threads", "must be >= 1, got " + std::to_string(threads));
  threads_ = threads;
}

void OnboardStack::reset() {
  for (auto& a : agents_) a = std::make_unique<AgentState>(params_);
  started_ = false;
  t_ = 0.0;
}

std::size_t OnboardStack::total_tracks() const {
  std::size_t n = 0;
  for (const auto& a : agents_) n += a->bank.size() + a->target.size();
  return n;
}

std::size_t OnboardStack::memory_bytes() const {
  std::size_t n = sizeof(*this) + agents_.capacity() * sizeof(agents_[0]);
  for (const auto& a : agents_) {
    n += sizeof(AgentState);
    n += (a->bank.size() + a->target.size()) * sizeof(Track);
  }
  for (const auto& w : scratch_) {
    n += sizeof(StackScratch);
    n += (w->obs_rows.capacity() + w->comm_rows.capacity()) * sizeof(StampedRow);
    n += w->nb_obs.capacity() * sizeof(NeighbourObservation);
    n += w->rel.capacity() * sizeof(NeighbourEstimate);
    n += w->v_cov.capacity() * sizeof(Mat2);
  }
  n += (obs_offsets_.capacity() + obs_order_.capacity() + comm_offsets_.capacity() +
        comm_order_.capacity() + index_fill_.capacity()) *
       sizeof(std::size_t);
  return n;
}

const NeighbourBank& OnboardStack::bank(int world, int agent) const {
  if (world < 0 || world >= n_worlds_) fail("world", "out of range: " + std::to_string(world));
  if (agent < 0 || agent >= n_agents_) fail("agent", "out of range: " + std::to_string(agent));
  return agents_[static_cast<std::size_t>(world) * n_agents_ + agent]->bank;
}

Vec6 OnboardStack::mrse_state(int world, int agent) const {
  bank(world, agent);  // range check
  return agents_[static_cast<std::size_t>(world) * n_agents_ + agent]->mrse.state();
}

void OnboardStack::validate(const SensorFrameView& f) const {
  check_time_stamp("t", f.t);
  // Stamps are >= 0 as in every component (the stack's time is 0 before its first step).
  if (f.t < 0.0) fail("t", "must be >= 0, got " + fmt(f.t));
  if (started_ && !(f.t > t_))
    fail("t", "must increase from one step to the next: " + fmt(f.t) + " after " + fmt(t_));
  const std::size_t total = agents_.size();
  auto need = [](const void* p, const char* field) {
    if (p == nullptr) fail(field, "missing array");
  };
  // One unsigned comparison per index: a negative v wraps beyond any n.
  auto index = [](const char* field, std::size_t i, std::int32_t v, int n) {
    if (static_cast<std::uint32_t>(v) >= static_cast<std::uint32_t>(n)) index_error(field, i, v, n);
  };
  if (f.n_obs > 0) {
    need(f.obs_world, "obs_world");
    need(f.obs_observer, "obs_observer");
    need(f.obs_observed, "obs_observed");
    need(f.obs_t, "obs_t");
    need(f.obs_z, "obs_z");
    need(f.obs_R, "obs_R");
  }
  // The UVDAR rows and the velocity messages have the same shape: (world, agent, other
  // agent, stamp, 2-vector) per row.
  auto sparse_rows = [&](std::size_t n, const char* world_f, const std::int32_t* world,
                         const char* agent_f, const std::int32_t* agent, const char* other_f,
                         const std::int32_t* other, const char* self_msg, const char* t_f,
                         const double* stamp, const char* v_f, const double* v) {
    // Locals: read once, not again per row (the calls on the failure paths would force that).
    const int nw = n_worlds_, na = n_agents_;
    const double t = f.t;
    for (std::size_t i = 0; i < n; ++i) {
      index(world_f, i, world[i], nw);
      index(agent_f, i, agent[i], na);
      index(other_f, i, other[i], na);
      if (other[i] == agent[i]) fail(row(other_f, i), self_msg);
      // >= 0 as every stamp (the frame's t, a NeighbourBank's), and not after the frame.
      if (!(stamp[i] >= 0.0 && stamp[i] <= t))
        fail(row(t_f, i), "must be finite, >= 0 and <= t = " + fmt(f.t) + ", got " + fmt(stamp[i]));
      if (!within_magnitude(v[2 * i]) || !within_magnitude(v[2 * i + 1]))
        fail(row(v_f, i), magnitude_message());
    }
  };
  sparse_rows(f.n_obs, "obs_world", f.obs_world, "obs_observer", f.obs_observer, "obs_observed",
              f.obs_observed, "an agent cannot observe itself", "obs_t", f.obs_t, "obs_z", f.obs_z);
  for (std::size_t i = 0; i < f.n_obs; ++i) check_cov_row("obs_R", f.obs_R, i);
  need(f.imu_acc, "imu_acc");
  need(f.vio_p, "vio_p");
  need(f.vio_v, "vio_v");
  need(f.vio_a, "vio_a");
  need(f.vio_count, "vio_count");
  need(f.vio_age_sum, "vio_age_sum");
  need(f.vio_ok, "vio_ok");
  need(f.goal_L, "goal_L");
  need(f.target_z, "target_z");
  need(f.target_R, "target_R");
  need(f.target_seen, "target_seen");
  for (std::size_t a = 0; a < total; ++a) {
    if (!within_magnitude(f.imu_acc[2 * a]) || !within_magnitude(f.imu_acc[2 * a + 1]))
      fail(row("imu_acc", a), magnitude_message());
    if (f.vio_ok[a]) {
      for (int k = 0; k < 2; ++k) {
        if (!within_magnitude(f.vio_p[2 * a + k]))
          fail(row("vio_p", a), magnitude_message() + " where vio_ok");
        if (!within_magnitude(f.vio_v[2 * a + k]))
          fail(row("vio_v", a), magnitude_message() + " where vio_ok");
        if (!within_magnitude(f.vio_a[2 * a + k]))
          fail(row("vio_a", a), magnitude_message() + " where vio_ok");
      }
      if (f.vio_count[a] < 0 || f.vio_count[a] > params_.fusion.max_features)
        fail(row("vio_count", a), "must lie in [0, C_f = " + fmt(params_.fusion.max_features) +
                                      "] where vio_ok, got " + std::to_string(f.vio_count[a]));
      if (!(f.vio_age_sum[a] >= 0.0) || !std::isfinite(f.vio_age_sum[a]))
        fail(row("vio_age_sum", a), "must be finite and >= 0");
    }
    const bool g0 = within_magnitude(f.goal_L[2 * a]), g1 = within_magnitude(f.goal_L[2 * a + 1]);
    const bool n0 = std::isnan(f.goal_L[2 * a]), n1 = std::isnan(f.goal_L[2 * a + 1]);
    if (!((g0 && g1) || (n0 && n1)))
      fail(row("goal_L", a),
           magnitude_message() + ", or NaN in both components (goal is the target)");
    if (f.target_seen[a]) {
      if (!within_magnitude(f.target_z[2 * a]) || !within_magnitude(f.target_z[2 * a + 1]))
        fail(row("target_z", a), magnitude_message() + " where target_seen");
      check_cov_row("target_R", f.target_R, a);
    }
  }
  // A stack built without communication had dropped the messages it was given: a frame made
  // for a communicating stack flew as without, silently.
  if (!comm_ && f.n_comm > 0)
    fail("comm_world",
         "the stack was built without communication (comm = false) and takes no "
         "velocity messages, got " +
             std::to_string(f.n_comm) + " rows");
  if (f.n_comm > 0) {
    need(f.comm_world, "comm_world");
    need(f.comm_receiver, "comm_receiver");
    need(f.comm_sender, "comm_sender");
    need(f.comm_t, "comm_t");
    need(f.comm_v, "comm_v");
  }
  sparse_rows(f.n_comm, "comm_world", f.comm_world, "comm_receiver", f.comm_receiver, "comm_sender",
              f.comm_sender, "an agent does not message itself", "comm_t", f.comm_t, "comm_v",
              f.comm_v);
}

namespace {

/// Counting sort of sparse rows by flat agent index (stable: rows keep their order).
void build_index(std::size_t n_rows, const std::int32_t* world, const std::int32_t* agent,
                 int n_agents, std::size_t total, std::vector<std::size_t>& offsets,
                 std::vector<std::size_t>& order, std::vector<std::size_t>& fill) {
  offsets.assign(total + 1, 0);
  order.resize(n_rows);
  // Rows already grouped by agent in increasing order (the sensor suite writes its UVDAR
  // rows so): the stable order is the identity, no scatter pass.
  bool grouped = true;
  std::size_t prev = 0;
  for (std::size_t i = 0; i < n_rows; ++i) {
    const std::size_t key = static_cast<std::size_t>(world[i]) * n_agents + agent[i];
    grouped = grouped && key >= prev;
    prev = key;
    ++offsets[key + 1];
  }
  for (std::size_t a = 0; a < total; ++a) offsets[a + 1] += offsets[a];
  if (grouped) {
    for (std::size_t i = 0; i < n_rows; ++i) order[i] = i;
    return;
  }
  fill.assign(offsets.begin(), offsets.end() - 1);
  for (std::size_t i = 0; i < n_rows; ++i)
    order[fill[static_cast<std::size_t>(world[i]) * n_agents + agent[i]]++] = i;
}

// The same message twice (receiver, sender and stamp equal) had updated the sender's track
// twice, as two independent measurements. Checked per receiver on the index, before any
// state changes. (Two UVDAR rows of one neighbour at one stamp may be two cameras'
// detections: those are independent and both applied.)
[[noreturn]] __attribute__((noinline, cold)) void repeat_error(const SensorFrameView& f,
                                                               std::size_t i, std::size_t j) {
  fail(row("comm_t", j), "a second message from sender " + std::to_string(f.comm_sender[i]) +
                             " to receiver " + std::to_string(f.comm_receiver[i]) + " of world " +
                             std::to_string(f.comm_world[i]) + " at the stamp of row " +
                             std::to_string(i) + " (" + fmt(f.comm_t[i]) +
                             "): a message is applied once");
}

void check_unique_messages(const SensorFrameView& f, std::size_t total,
                           const std::vector<std::size_t>& offsets,
                           const std::vector<std::size_t>& order, std::vector<std::size_t>& rows) {
  for (std::size_t a = 0; a < total; ++a) {
    const std::size_t lo = offsets[a], hi = offsets[a + 1];
    // A receiver's messages are sorted only when two of them share a sender bit (sender mod
    // 64): distinct senders below 64 never do (the simulation's usual case: a few senders).
    std::uint64_t seen = 0;
    bool shared = false;
    for (std::size_t p = lo; p < hi; ++p) {
      const std::uint64_t bit = std::uint64_t{1}
                                << (static_cast<unsigned>(f.comm_sender[order[p]]) & 63u);
      shared |= (seen & bit) != 0;
      seen |= bit;
    }
    if (!shared) continue;
    // By (sender, stamp, row): a repeat is two neighbours with the same sender and stamp,
    // O(k log k) (comparing every pair had cost k^2 / 2: 0.19 s a step for 1000 UAVs
    // messaging all-to-all). Reported: among the repeats, the pair of the lowest first row
    // and then the lowest second row (the rows of a receiver come in row order).
    rows.assign(order.begin() + static_cast<std::ptrdiff_t>(lo),
                order.begin() + static_cast<std::ptrdiff_t>(hi));
    std::sort(rows.begin(), rows.end(), [&f](std::size_t x, std::size_t y) {
      if (f.comm_sender[x] != f.comm_sender[y]) return f.comm_sender[x] < f.comm_sender[y];
      if (f.comm_t[x] != f.comm_t[y]) return f.comm_t[x] < f.comm_t[y];
      return x < y;
    });
    // A later pair of a group has a larger first row than the group's first pair, so the
    // lowest first row over all adjacent repeats is some group's first pair.
    constexpr std::size_t kNone = std::numeric_limits<std::size_t>::max();
    std::size_t first = kNone, second = kNone;
    for (std::size_t k = 0; k + 1 < rows.size(); ++k) {
      const std::size_t x = rows[k], y = rows[k + 1];
      if (f.comm_sender[x] == f.comm_sender[y] && f.comm_t[x] == f.comm_t[y] && x < first) {
        first = x;
        second = y;
      }
    }
    if (first != kNone) repeat_error(f, first, second);
  }
}

struct StepContext {
  const StackParams& params;
  bool comm;
  const SensorFrameView& f;
  const StackOutputView& out;
  const std::vector<std::size_t>& obs_offsets;
  const std::vector<std::size_t>& obs_order;
  const std::vector<std::size_t>& comm_offsets;
  const std::vector<std::size_t>& comm_order;
};

void step_agent(AgentState& s, StackScratch& w, std::size_t a, const StepContext& c) {
  const StackParams& P = c.params;
  const SensorFrameView& f = c.f;
  const double t = f.t;

  VioFrame vio;
  vio.ok = f.vio_ok[a];
  if (vio.ok) {
    vio.p = vec2_at(f.vio_p, a);
    vio.v = vec2_at(f.vio_v, a);
    vio.a = vec2_at(f.vio_a, a);
    vio.count = f.vio_count[a];
    vio.age_sum = f.vio_age_sum[a];
  }

  if (!s.started) {
    // Frame L has its origin at the start position: the MRSE starts there, at rest unless
    // VIO says otherwise; the first period has no previous command.
    Vec6 x0 = Vec6::Zero();
    if (vio.ok) {
      x0.segment<2>(2) = vio.v;
      x0.segment<2>(4) = vio.a;
    }
    s.mrse.reset(t, x0, Mat6(P.mrse.initial_covariance.asDiagonal()));
    s.fused.p = Vec2::Zero();
    s.fused.v = x0.segment<2>(2);
    // The acceleration limit of the first command starts from this velocity, held to the
    // speed limit: a VIO velocity above v_max had let the first commands exceed it.
    s.v_cmd = s.fused.v;
    clip_speed(s.v_cmd, P.flocking.v_max);
    s.t = t - P.nominal_period;
  }
  const double t_prev = s.t;
  const Vec2 p_prev = s.fused.p, v_prev = s.fused.v;
  // Self position at a stamp: the fused position of the last period advanced by the fused
  // velocity (the fused state of this period needs these very observations).
  auto self_at = [&](double stamp) -> Vec2 { return p_prev + v_prev * (stamp - t_prev); };

  // --- 1.-4. bank and MRSE events in stamp order ---
  // The UVDAR rows and the messages, each list in stamp order (ties by row), are walked
  // together: per stamp the UVDAR rows, then the messages, i.e. the order of one list of
  // all events sorted by (stamp, positions before velocities, row), without sorting one.
  sorted_rows(c.obs_order, c.obs_offsets[a], c.obs_offsets[a + 1], f.obs_t, w.obs_rows);
  if (c.comm)
    sorted_rows(c.comm_order, c.comm_offsets[a], c.comm_offsets[a + 1], f.comm_t, w.comm_rows);
  else
    w.comm_rows.clear();
  const Mat2 R_comm = Mat2::Identity() * (P.comm_velocity_sigma * P.comm_velocity_sigma);
  const Mat2 R_imu = Mat2::Identity() * (P.imu_sigma * P.imu_sigma);
  const StampedRow* obs = w.obs_rows.data();
  const StampedRow* comm = w.comm_rows.data();
  const std::size_t n_obs = w.obs_rows.size(), n_comm = w.comm_rows.size();
  std::size_t io = 0, ic = 0;
  // A message only updates the bank: the messages stamped before the next UVDAR stamp (all
  // of them after the last one) are applied in their order without a stamp of their own in
  // the walk, which is the same sequence of updates as walking their stamps one by one.
  auto apply_messages_while = [&](auto in_turn) {
    for (; ic < n_comm && in_turn(comm[ic].t); ++ic) {
      const std::size_t i = comm[ic].row;
      const std::int64_t id = f.comm_sender[i];
      s.bank.update_unchecked(id, comm[ic].t, Observed::Velocity, vec2_at(f.comm_v, i), R_comm,
                              s.bank.find(id));
    }
  };
  while (io < n_obs) {
    const double stamp = obs[io].t;
    apply_messages_while([stamp](double tc) { return tc < stamp; });
    // w.nb_obs keeps its size between stamps (and agents): entries [0, n_nb) are written
    // whole below, a new entry is appended only past the end, and the vector is cut to
    // n_nb before the MRSE reads it. (clear() + emplace_back() would zero ~20 words per
    // entry only to overwrite them.)
    std::size_t n_nb = 0;
    const bool mrse_ok = stamp >= s.mrse.stamp();
    const Vec2 self = self_at(stamp);  // the same for every row of the stamp
    // The rows were validated with the frame: the bank and the MRSE skip their checks.
    for (; io < n_obs && obs[io].t == stamp; ++io) {
      const std::size_t i = obs[io].row;
      const std::int64_t id = f.obs_observed[i];
      const Vec2 z = vec2_at(f.obs_z, i);
      const Mat2 R = mat2_at(f.obs_R, i);
      const Track* tr = s.bank.find(id);
      if (mrse_ok && tr != nullptr && stamp >= tr->t &&
          stamp - tr->t_last_position <= P.bank.timeout) {
        if (n_nb == w.nb_obs.size()) w.nb_obs.emplace_back();
        NeighbourObservation& o = w.nb_obs[n_nb++];
        o.id = id;
        // The velocity block before the prediction (the MRSE's h_v term reads the track as
        // it stood); the position prior is the track predicted to the stamp in place, which
        // the update below then finds at the stamp and does not predict again (bit for bit
        // the position block of the update's own prediction, computed once instead of twice).
        o.v = tr->x.segment<2>(2);
        o.v_cov = tr->P.block<2, 2>(2, 2);
        const Track& prior = s.bank.predict_track_unchecked(tr, stamp);
        o.p = prior.x.head<2>();
        o.p_cov = prior.P.topLeftCorner<2, 2>();
        o.z = z;
        o.R = R;
      }
      s.bank.update_unchecked(id, stamp, Observed::Position, z + self, R, tr);
    }
    apply_messages_while([stamp](double tc) { return tc == stamp; });  // after the rows
    if (n_nb > 0) {
      w.nb_obs.resize(n_nb);  // only ever shrinks here: no construction
      s.mrse.predict_unchecked(stamp, s.v_cmd);
      s.mrse.update_neighbours_unchecked(stamp, w.nb_obs);
    }
  }
  apply_messages_while([](double) { return true; });
  s.mrse.predict_unchecked(t, s.v_cmd);
  s.mrse.update_acceleration_unchecked(t, vec2_at(f.imu_acc, a), R_imu);

  // --- 5. VIO fusion ---
  const double dt = t - t_prev;
  if (P.fuse_vio) {
    s.fused = s.fusion.step_unchecked(dt, vio, s.mrse.state());
  } else {
    s.fused.p = s.mrse.state().head<2>();
    s.fused.v = s.mrse.state().segment<2>(2);
    s.fused.a = s.mrse.state().segment<2>(4);
    s.fused.lambda = 0.0;
    s.fused.lambda_e = 0.0;
  }
  const Vec2 p_self = s.fused.p, v_self = s.fused.v;

  // --- 6. bank to t, goal or target, relative states ---
  s.bank.predict(t);
  const bool run_velest = !c.comm && P.velocity_estimator;
  // In place over the scratch (resize keeps the capacity: no allocation, no per-entry
  // push_back); with_v_cov: also the tracks' velocity covariances, in the same pass.
  auto build_rel = [&](bool with_v_cov) {
    const std::vector<Track>& tracks = s.bank.tracks();
    const std::size_t n = tracks.size();
    w.rel.resize(n);
    if (with_v_cov) w.v_cov.resize(n);
    for (std::size_t k = 0; k < n; ++k) {
      const Track& tr = tracks[k];
      NeighbourEstimate& ne = w.rel[k];
      ne.id = tr.id;
      ne.p = tr.x.head<2>() - p_self;
      ne.v = tr.x.segment<2>(2) - v_self;
      ne.p_cov = tr.P.topLeftCorner<2, 2>();
      if (with_v_cov) w.v_cov[k] = tr.P.block<2, 2>(2, 2);
    }
  };
  build_rel(run_velest);

  Vec2 goal_rel = Vec2::Zero();
  bool goal_is_target = false;
  const Vec2 goal = vec2_at(f.goal_L, a);
  if (std::isfinite(goal(0))) {
    goal_rel = goal - p_self;
  } else {
    if (f.target_seen[a])
      s.target.update_unchecked(kTargetId, t, Observed::Position, vec2_at(f.target_z, a) + p_self,
                                mat2_at(f.target_R, a));
    s.target.predict(t);
    if (const Track* tg = s.target.find(kTargetId)) {
      goal_rel = tg->x.head<2>() - p_self;
      goal_is_target = true;
    }
    // No goal and no target track: goal_rel = 0 gives v_G = 0 (eq:vg) — hold formation.
  }

  // Velocities without communication: Algorithm 1 (eq:ve) on the relative states, its
  // continued estimates update the bank (h_v), and the relative states are rebuilt from it.
  if (run_velest) {
    // Unchecked: w.rel and w.v_cov come from the bank (unique ids, Kalman covariances), t
    // increases; eq:ve's v and R are finite and R symmetric positive definite. The ids are
    // agents' indices, never velocity.self_id (the constructor rejects one in that range).
    const std::vector<VelocityMeasurement>& ms =
        s.velest.step_unchecked(t, w.rel, v_self, goal_rel, goal_is_target, &w.v_cov);
    // A restarted estimate is the bank's own velocity with the bank's own covariance: no
    // new information, and fusing it would count that information twice (P_vv halved).
    bool updated = false;
    for (const VelocityMeasurement& m : ms) {
      if (m.restarted) continue;
      s.bank.update_unchecked(m.id, t, Observed::Velocity, m.v, m.R, s.bank.find(m.id));
      updated = true;
    }
    if (updated) build_rel(false);
  }

  // --- 7. selection + controller, 8. acceleration limit ---
  // Unchecked: P.flocking was validated with the stack's params, w.rel comes from the bank;
  // the acceleration limit gets finite speed-limited commands and dt >= 0 (t increases).
  FlockingOutput& fo = w.fo;
  flocking_command_unchecked(P.flocking, w.rel, goal_rel, goal_is_target, w.flocking_ws, fo);
  const Vec2 v_cmd = limit_acceleration_unchecked(P.flocking, s.v_cmd, fo.v_d, dt);
  s.v_cmd = v_cmd;
  s.heading = fo.heading;
  s.t = t;
  s.started = true;

  const StackOutputView& o = c.out;
  o.v_cmd[2 * a] = v_cmd(0);
  o.v_cmd[2 * a + 1] = v_cmd(1);
  o.heading_cmd[a] = fo.heading;
  o.p_est[2 * a] = p_self(0);
  o.p_est[2 * a + 1] = p_self(1);
  o.v_est[2 * a] = v_self(0);
  o.v_est[2 * a + 1] = v_self(1);
  o.lam[a] = s.fused.lambda;
  o.n_neighbours[a] = static_cast<std::int32_t>(fo.selected.size());
}

}  // namespace

void OnboardStack::step(const SensorFrameView& f, const StackOutputView& out) {
  validate(f);
  if (!out.v_cmd || !out.heading_cmd || !out.p_est || !out.v_est || !out.lam || !out.n_neighbours)
    fail("out", "missing output array");
  const std::size_t total = agents_.size();
  build_index(f.n_obs, f.obs_world, f.obs_observer, n_agents_, total, obs_offsets_, obs_order_,
              index_fill_);
  build_index(comm_ ? f.n_comm : 0, f.comm_world, f.comm_receiver, n_agents_, total, comm_offsets_,
              comm_order_, index_fill_);
  if (comm_ && f.n_comm > 1)
    check_unique_messages(f, total, comm_offsets_, comm_order_, repeat_rows_);
  const StepContext ctx{params_,    comm_,         f,          out, obs_offsets_,
                        obs_order_, comm_offsets_, comm_order_};

  // Contiguous agent ranges, one per thread; each agent touches only its own state and
  // output rows, so the result does not depend on the split.
  // At most one worker per kMinAgentsPerThread agents: a thread start costs about as much
  // as stepping a few agents. (The split never changes results, only where they are computed.)
  constexpr std::size_t kMinAgentsPerThread = 8;
  const std::size_t nt = std::max<std::size_t>(
      1, std::min<std::size_t>(static_cast<std::size_t>(threads_),
                               (total + kMinAgentsPerThread - 1) / kMinAgentsPerThread));
  while (scratch_.size() < nt) scratch_.push_back(std::make_unique<StackScratch>());
  std::vector<std::exception_ptr> errors(nt);
  auto run = [&](std::size_t k) {
    const std::size_t lo = total * k / nt, hi = total * (k + 1) / nt;
    try {
      StackScratch& w = *scratch_[k];
      for (std::size_t a = lo; a < hi; ++a) step_agent(*agents_[a], w, a, ctx);
    } catch (...) {
      errors[k] = std::current_exception();
    }
  };
  if (nt <= 1) {
    run(0);
  } else {
    std::vector<std::thread> pool;
    pool.reserve(nt - 1);
    for (std::size_t k = 1; k < nt; ++k) pool.emplace_back(run, k);
    run(0);
    for (auto& th : pool) th.join();
  }
  for (auto& err : errors)
    if (err) std::rethrow_exception(err);
  t_ = f.t;
  started_ = true;
}

StackOutput OnboardStack::step(const SensorFrameView& f) {
  const std::size_t total = agents_.size();
  StackOutput o;
  o.v_cmd.assign(2 * total, kNaN);
  o.heading_cmd.assign(total, kNaN);
  o.p_est.assign(2 * total, kNaN);
  o.v_est.assign(2 * total, kNaN);
  o.lam.assign(total, kNaN);
  o.n_neighbours.assign(total, 0);
  step(f, o.view());
  return o;
}

}  // namespace swarmfly
