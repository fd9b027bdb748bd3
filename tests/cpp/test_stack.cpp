// Tests of the batched onboard stack: its output equals the components composed by hand in
// the documented order of events, thread count does not change a single bit, an agent alone
// flies to its goal at v_G, and bad input throws std::invalid_argument naming the field
// without touching the state.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "stack_frame.hpp"
#include "swarmfly/flocking.hpp"
#include "swarmfly/fusion.hpp"
#include "swarmfly/mrse.hpp"
#include "swarmfly/neighbour_bank.hpp"
#include "swarmfly/stack.hpp"
#include "swarmfly/velocity.hpp"

namespace swarmfly {
namespace {

using Frame = test_support::StackFrame;

/// A deterministic scenario: B worlds of N agents on a line 12 m apart moving at 4 m/s
/// along x, each seeing every other agent within `range` with noise; velocity messages one
/// per neighbour at a stamp later than the UVDAR rows; VIO good.
struct Scenario {
  int B, N;
  double range = 30.0;
  /// Messages stamped before, at and between the UVDAR stamps too (not only after them).
  bool mixed_comm = false;
  /// Whether the frames carry the messages (a stack without communication refuses them);
  /// the random draws are the same either way.
  bool comm = true;
  std::mt19937_64 rng{12345};

  Frame frame(int k) {
    std::normal_distribution<double> n01(0.0, 1.0);
    Frame f;
    f.t = 0.1 * (k + 1);
    const std::size_t total = static_cast<std::size_t>(B) * N;
    auto pos = [&](int w, int i) {
      return Vec2(12.0 * i + 0.7 * w + 0.3 * std::sin(i + 0.2 * k), 2.0 * std::cos(i + w));
    };
    for (int w = 0; w < B; ++w)
      for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
          if (i == j) continue;
          const Vec2 rel = pos(w, j) - pos(w, i);
          if (rel.norm() > range) continue;
          if ((i + j + k) % 7 == 3) continue;  // an occasional dropout
          f.obs_world.push_back(w);
          f.obs_observer.push_back(i);
          f.obs_observed.push_back(j);
          // One expression for both lists: equal slots are equal doubles.
          auto slot_stamp = [&](int slot) { return f.t - 0.05 + 0.01 * slot; };
          f.obs_t.push_back(slot_stamp((i + j) % 3));
          const double s = 0.05 * rel.norm();
          f.obs_z.push_back(rel(0) + s * n01(rng));
          f.obs_z.push_back(rel(1) + s * n01(rng));
          const double v = s * s + 0.01;
          f.obs_R.insert(f.obs_R.end(), {v, 0.1 * v, 0.1 * v, 2.0 * v});
          if ((i * j + k) % 3 != 1) {
            f.comm_world.push_back(w);
            f.comm_receiver.push_back(i);
            f.comm_sender.push_back(j);
            f.comm_t.push_back(mixed_comm ? slot_stamp((i * j + k) % 5 - 1) : f.t - 0.02);
            f.comm_v.push_back(4.0 + 0.1 * n01(rng));
            f.comm_v.push_back(0.1 * n01(rng));
          }
        }
    for (std::size_t a = 0; a < total; ++a) {
      f.imu_acc.push_back(0.2 * n01(rng));
      f.imu_acc.push_back(0.2 * n01(rng));
      f.vio_p.push_back(4.0 * f.t + 0.1 * n01(rng));
      f.vio_p.push_back(0.1 * n01(rng));
      f.vio_v.push_back(4.0 + 0.1 * n01(rng));
      f.vio_v.push_back(0.1 * n01(rng));
      f.vio_a.push_back(0.1 * n01(rng));
      f.vio_a.push_back(0.1 * n01(rng));
      f.vio_count.push_back(static_cast<std::int32_t>(60 + (a * 7 + k) % 50));
      f.vio_age_sum.push_back(30.0 + static_cast<double>((a + k) % 9));
      f.vio_ok.push_back((a + k) % 11 != 5);
      f.goal_L.push_back(200.0);
      f.goal_L.push_back(10.0);
      f.target_z.push_back(0.0);
      f.target_z.push_back(0.0);
      f.target_R.insert(f.target_R.end(), {1.0, 0.0, 0.0, 1.0});
      f.target_seen.push_back(0);
    }
    if (!comm) {
      f.comm_world.clear();
      f.comm_receiver.clear();
      f.comm_sender.clear();
      f.comm_t.clear();
      f.comm_v.clear();
    }
    return f;
  }
};

StackParams test_params() {
  return StackParams();
}

/// One agent's components composed by hand, in the order of events of OnboardStack::step.
struct ByHand {
  static VelocityEstimatorParams velocity_of(const StackParams& p) {
    VelocityEstimatorParams v = p.velocity;
    v.flocking = p.flocking;  // homogeneity: the swarm's law is the stack's
    return v;
  }
  ByHand(const StackParams& p, bool comm_)
      : P(p), comm(comm_), bank(p.bank), mrse(p.mrse), fusion(p.fusion), velest(velocity_of(p)) {}
  StackParams P;
  bool comm;
  NeighbourBank bank;
  EnhancedMrse mrse;
  AdaptiveFusion fusion;
  VelocityEstimator velest;
  FusedState fused;
  Vec2 v_cmd = Vec2::Zero();
  double t_prev = 0.0;
  bool started = false;

  struct Row {
    double t;
    bool vel;
    std::int64_t id;
    Vec2 z;
    Mat2 R;
  };

  void step(const Frame& f, int w, int i, int N, Vec2& v_out, double& heading, Vec2& p_out,
            Vec2& v_est, double& lam, int& n_nb) {
    const std::size_t a = static_cast<std::size_t>(w) * N + i;
    VioFrame vio;
    vio.ok = f.vio_ok[a] != 0;
    if (vio.ok) {
      vio.p = Vec2(f.vio_p[2 * a], f.vio_p[2 * a + 1]);
      vio.v = Vec2(f.vio_v[2 * a], f.vio_v[2 * a + 1]);
      vio.a = Vec2(f.vio_a[2 * a], f.vio_a[2 * a + 1]);
      vio.count = f.vio_count[a];
      vio.age_sum = f.vio_age_sum[a];
    }
    if (!started) {
      Vec6 x0 = Vec6::Zero();
      if (vio.ok) {
        x0.segment<2>(2) = vio.v;
        x0.segment<2>(4) = vio.a;
      }
      mrse.reset(f.t, x0, Mat6(P.mrse.initial_covariance.asDiagonal()));
      fused.p.setZero();
      fused.v = x0.segment<2>(2);
      v_cmd = fused.v;
      t_prev = f.t - P.nominal_period;
    }
    std::vector<Row> rows;
    for (std::size_t r = 0; r < f.obs_world.size(); ++r)
      if (f.obs_world[r] == w && f.obs_observer[r] == i)
        rows.push_back(
            {f.obs_t[r], false, f.obs_observed[r], Vec2(f.obs_z[2 * r], f.obs_z[2 * r + 1]),
             (Mat2() << f.obs_R[4 * r], f.obs_R[4 * r + 1], f.obs_R[4 * r + 2], f.obs_R[4 * r + 3])
                 .finished()});
    for (std::size_t r = 0; comm && r < f.comm_world.size(); ++r)
      if (f.comm_world[r] == w && f.comm_receiver[r] == i)
        rows.push_back({f.comm_t[r], true, f.comm_sender[r],
                        Vec2(f.comm_v[2 * r], f.comm_v[2 * r + 1]), Mat2::Identity()});
    std::stable_sort(rows.begin(), rows.end(), [](const Row& x, const Row& y) {
      return x.t != y.t ? x.t < y.t : (!x.vel && y.vel);
    });
    const Vec2 p0 = fused.p, v0 = fused.v;
    std::size_t e = 0;
    while (e < rows.size()) {
      const double s = rows[e].t;
      std::vector<NeighbourObservation> nb;
      std::size_t end = e;
      while (end < rows.size() && rows[end].t == s) ++end;
      for (std::size_t k = e; k < end; ++k) {
        const Row& r = rows[k];
        if (r.vel) {
          bank.update_velocity(r.id, s, r.z,
                               Mat2::Identity() * P.comm_velocity_sigma * P.comm_velocity_sigma);
          continue;
        }
        if (s >= mrse.stamp() && bank.contains(r.id)) {
          Track tr = bank.track(r.id);  // a copy, predicted with the full eq:pred
          if (s >= tr.t && s - tr.t_last_position <= P.bank.timeout) {
            swarmfly::predict(tr.x, tr.P, P.bank.process_noise, s - tr.t);
            NeighbourObservation o;
            o.id = r.id;
            o.p = tr.x.head<2>();
            o.p_cov = tr.P.topLeftCorner<2, 2>();
            o.v = bank.track(r.id).x.segment<2>(2);
            o.v_cov = bank.track(r.id).P.block<2, 2>(2, 2);
            o.z = r.z;
            o.R = r.R;
            nb.push_back(o);
          }
        }
        bank.update_position(r.id, s, r.z + p0 + v0 * (s - t_prev), r.R);
      }
      if (!nb.empty()) {
        mrse.predict(s, v_cmd);
        mrse.update_neighbours(s, nb);
      }
      e = end;
    }
    mrse.predict(f.t, v_cmd);
    mrse.update_acceleration(f.t, Vec2(f.imu_acc[2 * a], f.imu_acc[2 * a + 1]),
                             Mat2::Identity() * P.imu_sigma * P.imu_sigma);
    const double dt = f.t - t_prev;
    fused = fusion.step(dt, vio, mrse.state());
    bank.predict(f.t);
    auto relative = [&] {
      std::vector<NeighbourEstimate> rel;
      for (const Track& tr : bank.tracks())
        rel.push_back({tr.id, tr.x.head<2>() - fused.p, tr.x.segment<2>(2) - fused.v,
                       tr.P.topLeftCorner<2, 2>()});
      return rel;
    };
    std::vector<NeighbourEstimate> rel = relative();
    const Vec2 goal(f.goal_L[2 * a], f.goal_L[2 * a + 1]);
    if (!comm && P.velocity_estimator) {
      std::vector<Mat2> vc;
      for (const Track& tr : bank.tracks()) vc.push_back(tr.P.block<2, 2>(2, 2));
      for (const VelocityMeasurement& m :
           velest.step(f.t, rel, fused.v, goal - fused.p, false, &vc))
        if (!m.restarted) bank.update_velocity(m.id, f.t, m.v, m.R);
      rel = relative();
    }
    const FlockingOutput fo = flocking_command(P.flocking, rel, goal - fused.p, false);
    v_cmd = limit_acceleration(P.flocking, v_cmd, fo.v_d, dt);
    t_prev = f.t;
    started = true;
    v_out = v_cmd;
    heading = fo.heading;
    p_out = fused.p;
    v_est = fused.v;
    lam = fused.lambda;
    n_nb = static_cast<int>(fo.selected.size());
  }
};

void expect_equals_by_hand(bool comm, bool mixed_comm) {
  const int B = 2, N = 4;
  const StackParams P = test_params();
  OnboardStack stack(B, N, P, comm, 1);
  std::vector<ByHand> hand(B * N, ByHand(P, comm));
  Scenario sc{B, N};
  sc.mixed_comm = mixed_comm;
  sc.comm = comm;
  int total_neighbours = 0;
  for (int k = 0; k < 12; ++k) {
    const Frame f = sc.frame(k);
    const StackOutput out = stack.step(f.view());
    for (int w = 0; w < B; ++w)
      for (int i = 0; i < N; ++i) {
        const std::size_t a = static_cast<std::size_t>(w) * N + i;
        Vec2 v, p, ve;
        double h, lam;
        int nn;
        hand[a].step(f, w, i, N, v, h, p, ve, lam, nn);
        EXPECT_NEAR(out.v_cmd[2 * a], v(0), 1e-9) << "k " << k << " agent " << a;
        EXPECT_NEAR(out.v_cmd[2 * a + 1], v(1), 1e-9);
        EXPECT_NEAR(out.heading_cmd[a], h, 1e-9);
        EXPECT_NEAR(out.p_est[2 * a], p(0), 1e-9);
        EXPECT_NEAR(out.p_est[2 * a + 1], p(1), 1e-9);
        EXPECT_NEAR(out.v_est[2 * a], ve(0), 1e-9);
        EXPECT_NEAR(out.v_est[2 * a + 1], ve(1), 1e-9);
        EXPECT_NEAR(out.lam[a], lam, 1e-12);
        EXPECT_EQ(out.n_neighbours[a], nn);
        total_neighbours += nn;
        const Vec6 m = stack.mrse_state(w, i);
        EXPECT_LT((m - hand[a].mrse.state()).cwiseAbs().maxCoeff(), 1e-9);
        ASSERT_EQ(stack.bank(w, i).size(), hand[a].bank.size());
      }
  }
  EXPECT_GT(total_neighbours, 0);  // the comparison exercised the controller with neighbours
}

class StackByHand : public ::testing::TestWithParam<bool> {};

TEST_P(StackByHand, EqualsComponentsComposedByHand) {
  expect_equals_by_hand(GetParam(), false);  // with messages, or with Algorithm 1 instead
}

INSTANTIATE_TEST_SUITE_P(CommOnOff, StackByHand, ::testing::Bool());

TEST(Stack, MessagesBeforeAtAndBetweenUvdarStampsKeepTheOrderOfEvents) {
  // The stack applies the messages stamped before a UVDAR stamp without walking their
  // stamps, those at a UVDAR stamp after its rows (and after the MRSE's priors are read),
  // and the rest after the last one: the by-hand composition walks one sorted list.
  expect_equals_by_hand(true, true);
}

/// Two stacks without communication on the same frames, with Algorithm 1 (a) and without
/// it (b), so that their banks can be compared.
struct WithAndWithoutAlgorithmOne {
  static StackParams without_it() {
    StackParams p = test_params();
    p.velocity_estimator = false;
    return p;
  }
  WithAndWithoutAlgorithmOne(int B, int N)
      : a(B, N, test_params(), false, 1), b(B, N, without_it(), false, 1), sa{B, N}, sb{B, N} {
    sa.comm = sb.comm = false;
  }
  void step(int k) {
    const Frame fa = sa.frame(k), fb = sb.frame(k);
    a.step(fa.view());
    b.step(fb.view());
  }
  OnboardStack a, b;
  Scenario sa, sb;
};

TEST(Stack, ARestartedVelocityEstimateIsNotFusedIntoTheBank) {
  // A restarted eq:ve estimate is the bank's own velocity with the bank's own covariance:
  // fusing it would halve P_vv with no new information. A track's first period restarts its
  // estimate, so it is that of a stack without Algorithm 1, bit for bit (in the first period
  // every track; the commands, and so the self-estimates, are the same until then); in its
  // second period the continued estimate is fused and its velocity covariance shrinks.
  const int N = 4;
  WithAndWithoutAlgorithmOne s(1, N);
  std::vector<std::vector<std::int64_t>> seen(N);  // ids tracked in the first period
  int fresh = 0, continued = 0;
  for (int k = 0; k < 2; ++k) {
    s.step(k);
    for (int i = 0; i < N; ++i) {
      const std::vector<Track>& ta = s.a.bank(0, i).tracks();
      const std::vector<Track>& tb = s.b.bank(0, i).tracks();
      ASSERT_EQ(ta.size(), tb.size());
      for (std::size_t j = 0; j < ta.size(); ++j) {
        ASSERT_EQ(ta[j].id, tb[j].id);
        const bool old = std::count(seen[i].begin(), seen[i].end(), ta[j].id) > 0;
        if (!old) {
          ++fresh;
          EXPECT_EQ(ta[j].x, tb[j].x) << "k " << k << " agent " << i << " id " << ta[j].id;
          EXPECT_EQ(ta[j].P, tb[j].P) << "k " << k << " agent " << i << " id " << ta[j].id;
        } else {
          ++continued;
          const double pa = ta[j].P.block<2, 2>(2, 2).trace();
          const double pb = tb[j].P.block<2, 2>(2, 2).trace();
          EXPECT_LT(pa, 0.9 * pb) << "agent " << i << " id " << ta[j].id;
        }
        if (k == 0) seen[i].push_back(ta[j].id);
      }
    }
  }
  EXPECT_GT(fresh, 0);
  EXPECT_GT(continued, 0);
}

TEST(Stack, ThreadCountDoesNotChangeABit) {
  const int B = 3, N = 7;
  for (bool comm : {true, false}) {
    std::vector<std::vector<double>> runs;
    for (int threads : {1, 2, 5}) {
      OnboardStack stack(B, N, test_params(), comm, threads);
      Scenario sc{B, N};
      sc.comm = comm;
      std::vector<double> all;
      for (int k = 0; k < 8; ++k) {
        const StackOutput o = stack.step(sc.frame(k).view());
        for (const auto* v : {&o.v_cmd, &o.heading_cmd, &o.p_est, &o.v_est, &o.lam})
          all.insert(all.end(), v->begin(), v->end());
        for (int n : o.n_neighbours) all.push_back(n);
      }
      runs.push_back(all);
    }
    for (std::size_t r = 1; r < runs.size(); ++r) {
      ASSERT_EQ(runs[r].size(), runs[0].size());
      EXPECT_EQ(0, std::memcmp(runs[r].data(), runs[0].data(), runs[0].size() * sizeof(double)));
    }
  }
}

/// The frame with its UVDAR rows and its messages each permuted by perm_obs / perm_comm
/// (row r of the result is row perm[r] of f).
Frame permuted(const Frame& f, const std::vector<std::size_t>& perm_obs,
               const std::vector<std::size_t>& perm_comm) {
  Frame g = f;
  for (std::size_t r = 0; r < perm_obs.size(); ++r) {
    const std::size_t q = perm_obs[r];
    g.obs_world[r] = f.obs_world[q];
    g.obs_observer[r] = f.obs_observer[q];
    g.obs_observed[r] = f.obs_observed[q];
    g.obs_t[r] = f.obs_t[q];
    for (int k = 0; k < 2; ++k) g.obs_z[2 * r + k] = f.obs_z[2 * q + k];
    for (int k = 0; k < 4; ++k) g.obs_R[4 * r + k] = f.obs_R[4 * q + k];
  }
  for (std::size_t r = 0; r < perm_comm.size(); ++r) {
    const std::size_t q = perm_comm[r];
    g.comm_world[r] = f.comm_world[q];
    g.comm_receiver[r] = f.comm_receiver[q];
    g.comm_sender[r] = f.comm_sender[q];
    g.comm_t[r] = f.comm_t[q];
    for (int k = 0; k < 2; ++k) g.comm_v[2 * r + k] = f.comm_v[2 * q + k];
  }
  return g;
}

TEST(Stack, RowOrderDoesNotMatterWhenStampsAreDistinct) {
  // With every stamp distinct, the documented order of events (by stamp) fixes the result
  // whatever the order of the rows in the frame: rows grouped by agent in order (the CSR
  // index's identity path) or not (its scatter path), and each agent's rows in stamp order
  // or reversed/shuffled (its per-agent sort: insertion sort for a few rows, std::sort
  // beyond 32; N = 40 in range gives 39 UVDAR rows per agent).
  for (int N : {5, 40}) {
    for (bool comm : {true, false}) {
      const int B = 2;
      Scenario sc{B, N};
      sc.range = 1e4;
      sc.comm = comm;
      std::mt19937_64 shuffle_rng(7);
      std::vector<OnboardStack> stacks;
      for (int v = 0; v < 3; ++v) stacks.emplace_back(B, N, test_params(), comm, 1);
      for (int k = 0; k < 6; ++k) {
        Frame f = sc.frame(k);
        // distinct stamps, all in (t - 0.1, t]
        for (std::size_t r = 0; r < f.obs_t.size(); ++r)
          f.obs_t[r] -= 1e-6 * static_cast<double>(r + 1);
        for (std::size_t r = 0; r < f.comm_t.size(); ++r)
          f.comm_t[r] -= 1e-6 * static_cast<double>(r + 1);
        std::vector<std::size_t> po(f.obs_t.size()), pc(f.comm_t.size());
        for (std::size_t r = 0; r < po.size(); ++r) po[r] = po.size() - 1 - r;  // reversed
        for (std::size_t r = 0; r < pc.size(); ++r) pc[r] = r;
        std::shuffle(pc.begin(), pc.end(), shuffle_rng);
        std::vector<std::size_t> so(po.size());
        for (std::size_t r = 0; r < so.size(); ++r) so[r] = r;
        std::shuffle(so.begin(), so.end(), shuffle_rng);
        const Frame frames[3] = {f, permuted(f, po, pc), permuted(f, so, pc)};
        std::vector<StackOutput> outs;
        for (int v = 0; v < 3; ++v) outs.push_back(stacks[v].step(frames[v].view()));
        for (int v = 1; v < 3; ++v) {
          const std::string where = "N " + std::to_string(N) + " comm " + std::to_string(comm) +
                                    " k " + std::to_string(k);
          EXPECT_EQ(outs[v].v_cmd, outs[0].v_cmd) << where;
          EXPECT_EQ(outs[v].heading_cmd, outs[0].heading_cmd) << where;
          EXPECT_EQ(outs[v].p_est, outs[0].p_est) << where;
          EXPECT_EQ(outs[v].v_est, outs[0].v_est) << where;
          EXPECT_EQ(outs[v].lam, outs[0].lam) << where;
          EXPECT_EQ(outs[v].n_neighbours, outs[0].n_neighbours) << where;
        }
      }
      for (int w = 0; w < B; ++w)
        for (int i = 0; i < N; ++i) {
          const Vec6 m = stacks[0].mrse_state(w, i);
          for (int v = 1; v < 3; ++v) EXPECT_TRUE(stacks[v].mrse_state(w, i) == m);
        }
      EXPECT_GT(stacks[0].total_tracks(), static_cast<std::size_t>(B * N));
    }
  }
}

TEST(Stack, LoneAgentFliesToGoalAtGroupSpeed) {
  StackParams P = test_params();
  OnboardStack stack(1, 1, P, false, 1);
  Scenario sc{1, 1};
  sc.comm = false;
  const Vec2 goal(300.0, -400.0);  // far beyond d_max: v_G = v_D
  Vec2 v = Vec2::Zero(), p = Vec2::Zero();
  for (int k = 0; k < 60; ++k) {
    Frame f = sc.frame(k);
    f.goal_L = {goal(0), goal(1)};
    const StackOutput o = stack.step(f.view());
    v = Vec2(o.v_cmd[0], o.v_cmd[1]);
    p = Vec2(o.p_est[0], o.p_est[1]);
    EXPECT_EQ(o.n_neighbours[0], 0);
  }
  EXPECT_NEAR(v.norm(), P.flocking.v_D, 1e-9);
  EXPECT_NEAR(v.normalized().dot((goal - p).normalized()), 1.0, 1e-9);
}

void expect_field_error(OnboardStack& s, const SensorFrameView& f, const std::string& field) {
  try {
    s.step(f);
    ADD_FAILURE() << "no exception for " << field;
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()).rfind(field, 0), 0u) << e.what();
  }
}

TEST(Stack, PeriodsLongerThanMaxGapLeaveAlgorithmOneNothingToFuse) {
  // Over max_gap every eq:ve state restarts, every period, and a restart is not fused: the
  // banks are those of a stack without Algorithm 1, bit for bit (why the simulation refuses
  // dt > stack.velocity.max_gap at load). At periods within max_gap they differ.
  const int N = 4;
  for (int spacing : {6, 1}) {  // frames 0.6 s apart (> max_gap 0.5), then 0.1 s
    WithAndWithoutAlgorithmOne s(1, N);
    bool differ = false;
    for (int k = 0; k < 4; ++k) {
      s.step(spacing * k);
      for (int i = 0; i < N; ++i) {
        const std::vector<Track>& ta = s.a.bank(0, i).tracks();
        const std::vector<Track>& tb = s.b.bank(0, i).tracks();
        ASSERT_EQ(ta.size(), tb.size());
        for (std::size_t j = 0; j < ta.size(); ++j) differ |= !(ta[j].P == tb[j].P);
      }
    }
    EXPECT_EQ(differ, spacing == 1) << "frames " << spacing << " periods apart";
  }
}

TEST(Stack, BadInputNamesTheFieldAndLeavesStateUntouched) {
  const int B = 2, N = 3;
  OnboardStack stack(B, N, test_params(), true, 2);
  Scenario sc{B, N};
  const Frame good = sc.frame(0);
  ASSERT_GT(good.obs_world.size(), 1u);
  ASSERT_GT(good.comm_world.size(), 0u);
  {
    Frame f = good;
    f.obs_observed[0] = N;
    expect_field_error(stack, f.view(), "obs_observed[0]");
  }
  {
    Frame f = good;
    f.obs_world[0] = -1;
    expect_field_error(stack, f.view(), "obs_world[0]");
  }
  {
    Frame f = good;
    f.obs_z[1] = std::nan("");
    expect_field_error(stack, f.view(), "obs_z[0]");
  }
  {
    Frame f = good;
    f.obs_R[4 * 1 + 3] = -1.0;
    expect_field_error(stack, f.view(), "obs_R[1]");
  }
  {
    // An exactly symmetric row with a subnormal determinant (1e-155 I): the fast path of the
    // row check had passed it ("> 0") and the MRSE inverted it to a NaN fix.
    Frame f = good;
    for (int k = 0; k < 4; ++k) f.obs_R[4 * 1 + k] = (k == 0 || k == 3) ? 1e-155 : 0.0;
    expect_field_error(stack, f.view(), "obs_R[1]");
  }
  {
    Frame f = good;
    f.imu_acc[3] = INFINITY;
    expect_field_error(stack, f.view(), "imu_acc[1]");
  }
  {
    Frame f = good;
    f.vio_ok[2] = 1;
    f.vio_p[4] = std::nan("");
    expect_field_error(stack, f.view(), "vio_p[2]");
  }
  {
    Frame f = good;
    f.goal_L[0] = std::nan("");  // half NaN
    expect_field_error(stack, f.view(), "goal_L[0]");
  }
  {
    Frame f = good;
    f.comm_sender[0] = f.comm_receiver[0];
    expect_field_error(stack, f.view(), "comm_sender[0]");
  }
  {
    Frame f = good;
    f.obs_t[1] = -0.01;  // before time 0, as no stamp may be
    expect_field_error(stack, f.view(), "obs_t[1]");
  }
  {
    Frame f = good;
    f.comm_t[0] = std::nan("");
    expect_field_error(stack, f.view(), "comm_t[0]");
  }
  {
    // the same message twice (appended: the index takes its scatter path)
    Frame f = good;
    const std::size_t K = f.comm_world.size();
    f.comm_world.push_back(f.comm_world[0]);
    f.comm_receiver.push_back(f.comm_receiver[0]);
    f.comm_sender.push_back(f.comm_sender[0]);
    f.comm_t.push_back(f.comm_t[0]);
    f.comm_v.insert(f.comm_v.end(), {f.comm_v[0], f.comm_v[1]});
    expect_field_error(stack, f.view(), "comm_t[" + std::to_string(K) + "]");
  }
  {
    // messages to a stack built without communication
    OnboardStack bare(B, N, test_params(), false, 2);
    expect_field_error(bare, good.view(), "comm_world");
    EXPECT_EQ(bare.total_tracks(), 0u);
  }
  EXPECT_EQ(stack.total_tracks(), 0u);  // nothing was applied
  stack.step(good.view());
  EXPECT_GT(stack.total_tracks(), 0u);
  Frame back = sc.frame(1);
  back.t = good.t;  // no time step
  expect_field_error(stack, back.view(), "t");
  back.t = good.t - 0.05;  // negative step
  expect_field_error(stack, back.view(), "t");
}

TEST(Stack, TracksGrowWithObservationsNotSquared) {
  // Each agent sees only its neighbours within range on a long line: tracks ~ 4 per agent
  // whatever N, so memory per agent stays flat from N = 50 to N = 500.
  std::vector<double> per_agent;
  for (int N : {50, 500}) {
    OnboardStack stack(1, N, test_params(), true, 1);
    Scenario sc{1, N};
    sc.range = 25.0;
    for (int k = 0; k < 3; ++k) stack.step(sc.frame(k).view());
    EXPECT_LE(stack.total_tracks(), static_cast<std::size_t>(4 * N));
    per_agent.push_back(static_cast<double>(stack.memory_bytes()) / N);
  }
  EXPECT_LT(per_agent[1], 1.2 * per_agent[0]);
}

}  // namespace
}  // namespace swarmfly
