// Sensor simulation core: RNG samplers, UVDAR model, pair search, suite statistics.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "swarmfly/sensors.hpp"

namespace swarmfly {
namespace {

constexpr double kPi = 3.14159265358979323846;

TEST(SensorRng, SameSeedSameStreamDifferentSeedsDiffer) {
  Rng a(7), b(7), c(8);
  bool differ = false;
  for (int k = 0; k < 100; ++k) {
    const std::uint64_t x = a.next();
    EXPECT_EQ(x, b.next());
    differ = differ || x != c.next();
  }
  EXPECT_TRUE(differ);
}

TEST(SensorRng, NormalAndStudentMoments) {
  Rng r(1);
  const int n = 200000;
  double s = 0, s2 = 0, t2 = 0, t4 = 0;
  int beyond2 = 0, beyond_tail = 0;
  for (int k = 0; k < n; ++k) {
    const double x = r.normal();
    s += x;
    s2 += x * x;
    beyond2 += std::abs(x) > 2.0 ? 1 : 0;
    beyond_tail += std::abs(x) > 3.442619855899 ? 1 : 0;  // the ziggurat's tail region
    const double t = r.student_t(5.0);
    t2 += t * t;
    t4 += t * t * t * t;
  }
  EXPECT_NEAR(s / n, 0.0, 4.0 / std::sqrt(n));
  EXPECT_NEAR(s2 / n, 1.0, 0.01);
  // P(|x| > 2) = 0.0455, P(|x| > 3.4426) = 5.76e-4 (4 standard errors)
  EXPECT_NEAR(beyond2 / double(n), 0.04550, 4 * std::sqrt(0.0455 / n));
  EXPECT_NEAR(beyond_tail / double(n), 5.76e-4, 4 * std::sqrt(5.76e-4 / n));
  EXPECT_NEAR(t2 / n, 5.0 / 3.0, 0.05);              // var of t(5) = dof / (dof - 2)
  EXPECT_GT((t4 / n) / ((t2 / n) * (t2 / n)), 4.5);  // kurtosis 9 (normal: 3)
}

TEST(SensorRng, BinomialMeanAndVariance) {
  Rng r(3);
  for (const auto& [n, p] : std::vector<std::pair<std::int64_t, double>>{
           {10, 0.3}, {165, 0.92}, {30, 0.5}, {5000, 0.5}, {200, 0.0}, {200, 1.0}}) {
    const int reps = 20000;
    double s = 0, s2 = 0;
    for (int k = 0; k < reps; ++k) {
      const auto x = static_cast<double>(r.binomial(n, p));
      ASSERT_GE(x, 0.0);
      ASSERT_LE(x, static_cast<double>(n));
      s += x;
      s2 += x * x;
    }
    const double mean = s / reps, var = s2 / reps - mean * mean;
    const double v = static_cast<double>(n) * p * (1 - p);
    EXPECT_NEAR(mean, static_cast<double>(n) * p, 5.0 * std::sqrt(v / reps) + 1e-12)
        << n << " " << p;
    if (v > 0) {
      EXPECT_NEAR(var / v, 1.0, 0.06) << n << " " << p;
    }
  }
}

// Goodness of fit of the whole distribution (not only two moments) for the (n, p) the VIO
// model draws: the death draw (c_f ~ 165, survive ~ 0.9), the birth draw (deficit, 0.5),
// a small mean (inversion from 0) and pairs at both samplers' switch. The pmf is computed
// here from lgamma, independently of the samplers' recurrences. Cells with an expected
// count below 5 are pooled; the statistic must stay below the chi-square 0.999 quantile
// (Wilson-Hilferty), so a correct sampler fails one pair in a thousand seeds.
TEST(SensorRng, BinomialChiSquareAgainstPmf) {
  Rng r(11);
  for (const auto& [n, p] : std::vector<std::pair<std::int64_t, double>>{{165, 0.9},
                                                                         {200, 0.5},
                                                                         {30, 0.02},
                                                                         {52, 0.5},
                                                                         {80, 0.1},
                                                                         {79, 0.1},
                                                                         {2000, 0.97},
                                                                         {1500, 0.3}}) {
    const int reps = 200000;
    std::vector<double> count(static_cast<std::size_t>(n) + 1, 0.0);
    const double lp = std::log(p), l1mp = std::log1p(-p);
    for (int k = 0; k < reps; ++k)  // every other draw with the logs given, as the VIO does
      count[static_cast<std::size_t>(k % 2 ? r.binomial(n, p, lp, l1mp) : r.binomial(n, p))] += 1.0;
    std::vector<double> e_cell, o_cell;  // pooled cells
    double exp_pool = 0.0, obs_pool = 0.0;
    for (std::int64_t x = 0; x <= n; ++x) {
      const auto dn = static_cast<double>(n), dx = static_cast<double>(x);
      const double lpmf = std::lgamma(dn + 1.0) - std::lgamma(dx + 1.0) -
                          std::lgamma(dn - dx + 1.0) + dx * std::log(p) +
                          (dn - dx) * std::log1p(-p);
      exp_pool += reps * std::exp(lpmf);
      obs_pool += count[static_cast<std::size_t>(x)];
      if (exp_pool >= 5.0) {
        e_cell.push_back(exp_pool);
        o_cell.push_back(obs_pool);
        exp_pool = obs_pool = 0.0;
      }
    }
    ASSERT_FALSE(e_cell.empty());
    e_cell.back() += exp_pool;  // the upper tail joins the last cell
    o_cell.back() += obs_pool;
    double chi2 = 0.0;
    for (std::size_t c = 0; c < e_cell.size(); ++c)
      chi2 += (o_cell[c] - e_cell[c]) * (o_cell[c] - e_cell[c]) / e_cell[c];
    const auto cells = static_cast<int>(e_cell.size());
    const double k = cells - 1.0, z = 3.0902;  // dof, 0.999 normal quantile
    const double crit = k * std::pow(1.0 - 2.0 / (9.0 * k) + z * std::sqrt(2.0 / (9.0 * k)), 3);
    EXPECT_LT(chi2, crit) << "n=" << n << " p=" << p << " cells=" << cells;
    EXPECT_GT(cells, 3) << n << " " << p;
  }
}

TEST(SensorRng, BinomialTableDrawsWhatBinomialDraws) {
  // the tabulated sampler must be the same sampler: same values and same stream, on both
  // branches (inversion from 0 and the modal search), flipped or not, inside and beyond
  // the table, and at the p = 0 and p = 1 limits
  for (const double p : {0.0, 0.02, 0.3, 0.5, 0.7, 0.98, 1.0}) {
    const std::int64_t n_max = 150;
    const BinomialTable table(p, n_max);
    const double lp = std::log(p), l1mp = std::log1p(-p);
    Rng a(5), b(5);
    for (int rep = 0; rep < 20; ++rep)
      for (std::int64_t n = 0; n <= n_max + 30; ++n)
        ASSERT_EQ(table(a, n), b.binomial(n, p, lp, l1mp)) << "p=" << p << " n=" << n;
    EXPECT_EQ(a.next(), b.next()) << "p=" << p;
  }
  EXPECT_THROW(BinomialTable(1.5, 10), std::invalid_argument);
}

UvdarParams quiet() {
  UvdarParams p;
  p.p_dropout = p.p_false = p.p_marker_miss = 0.0;
  return p;
}

TEST(SensorUvdar, BlindSpotAndRange) {
  Rng r(0);
  const UvdarParams p = quiet();
  const double deg[] = {0.0, 150.0, 159.0, 161.0, 180.0, -159.0, -161.0};
  const bool expect[] = {true, true, true, false, false, true, false};
  for (int k = 0; k < 7; ++k) {
    const double a = deg[k] * kPi / 180.0;
    EXPECT_EQ(uvdar_measure(p, r, 10 * std::cos(a), 10 * std::sin(a), 0.0).visible, expect[k])
        << deg[k];
    // the blind spot turns with the heading
    EXPECT_EQ(uvdar_measure(p, r, 10 * std::cos(a + 1.0), 10 * std::sin(a + 1.0), 1.0).visible,
              expect[k]);
  }
  EXPECT_TRUE(uvdar_measure(p, r, 29.0, 0.0, 0.0).visible);
  EXPECT_FALSE(uvdar_measure(p, r, 31.0, 0.0, 0.0).visible);
  EXPECT_FALSE(uvdar_measure(p, r, 0.3, 0.0, 0.0).visible);
}

TEST(SensorUvdar, ThreeMarkerNoiseAndClaimedCovariance) {
  Rng r(5);
  UvdarParams p = quiet();
  p.p_three_markers = 1.0;
  p.claim_scale = 2.0;
  const int n = 40000;
  const double d = 20.0;
  double sr = 0, sl = 0;
  for (int k = 0; k < n; ++k) {
    const double b = -2.0 + 4.0 * k / n;
    const UvdarSample s = uvdar_measure(p, r, d * std::cos(b), d * std::sin(b), b);
    ASSERT_TRUE(s.visible);
    const double ex = s.z[0] - d * std::cos(b), ey = s.z[1] - d * std::sin(b);
    const double rad = ex * std::cos(b) + ey * std::sin(b);
    const double lat = -ex * std::sin(b) + ey * std::cos(b);
    sr += rad * rad;
    sl += lat * lat;
    // R: symmetric positive definite, claim_scale x (0.10 dm)^2 along the measured bearing
    const double dm = std::hypot(s.z[0], s.z[1]);
    const double ux = s.z[0] / dm, uy = s.z[1] / dm;
    EXPECT_EQ(s.R[1], s.R[2]);
    EXPECT_GT(s.R[0], 0.0);
    EXPECT_GT(s.R[0] * s.R[3] - s.R[1] * s.R[2], 0.0);
    const double rr = ux * (s.R[0] * ux + s.R[1] * uy) + uy * (s.R[2] * ux + s.R[3] * uy);
    const double ll = uy * (s.R[0] * uy - s.R[1] * ux) - ux * (s.R[2] * uy - s.R[3] * ux);
    EXPECT_NEAR(rr, 2.0 * std::pow(0.10 * dm, 2), 1e-9 * rr);
    EXPECT_NEAR(ll, 2.0 * std::pow(0.012 * dm, 2), 1e-9 * rr);
  }
  EXPECT_NEAR(std::sqrt(sr / n), 0.10 * d, 0.03 * 0.10 * d);
  EXPECT_NEAR(std::sqrt(sl / n), 0.012 * d, 0.05 * 0.012 * d);
}

TEST(SensorPairs, CellListEqualsAllPairs) {
  Rng r(11);
  const int n = 700;
  std::vector<double> p(2 * n);
  for (double& x : p) x = r.uniform(0.0, 300.0);
  PairSearch ps;
  std::vector<std::int32_t> pi, pj;
  ps.run(p.data(), n, 17.0, pi, pj);
  std::vector<std::int32_t> qi, qj;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (i != j && std::pow(p[2 * j] - p[2 * i], 2) + std::pow(p[2 * j + 1] - p[2 * i + 1], 2) <=
                        17.0 * 17.0) {
        qi.push_back(i);
        qj.push_back(j);
      }
  EXPECT_GT(qi.size(), 1000u);
  EXPECT_EQ(pi, qi);
  EXPECT_EQ(pj, qj);
  // a sparse swarm (cells coarsened) gives the same pairs too
  for (int k = 0; k < 10; ++k) p[2 * k] += 1e6 * k;
  ps.run(p.data(), n, 17.0, pi, pj);
  std::set<std::pair<int, int>> got;
  for (std::size_t k = 0; k < pi.size(); ++k) got.insert({pi[k], pj[k]});
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const bool near =
          i != j && std::pow(p[2 * j] - p[2 * i], 2) + std::pow(p[2 * j + 1] - p[2 * i + 1], 2) <=
                        17.0 * 17.0;
      ASSERT_EQ(near, got.count({i, j}) == 1) << i << " " << j;
    }
}

TEST(SensorSuiteTest, ImuBiasWalkVariance) {
  SensorParams sp;
  sp.imu.bias_initial_sigma = 0.0;
  sp.imu.bias_random_walk = 0.01;
  const int n = 4000;
  SensorSuite s(1, n, sp, SensorSeeds::from_seed(1));
  WorldBuffers tr(n);
  for (int i = 0; i < n; ++i) tr.p[2 * i] = tr.p_prev[2 * i] = 100.0 * i;  // nobody in range
  AgentOutputBuffers o(n);
  for (int k = 0; k < 100; ++k) s.sense(tr.view(0.1 * k, 0.1 * (k + 1)), o.out());
  double s2 = 0;
  for (const double b : s.imu_bias()) s2 += b * b;
  EXPECT_NEAR(std::sqrt(s2 / (2 * n)), 0.01 * std::sqrt(10.0), 0.03 * 0.01 * std::sqrt(10.0));
  EXPECT_EQ(s.uvdar().size(), 0u);
}

TEST(SensorSuiteTest, CommLatencyLossAndRange) {
  SensorParams sp;
  sp.comm.enabled = true;
  sp.comm.p_loss = 0.25;
  sp.comm.latency = 0.15;
  sp.comm.max_range = 50.0;
  const int n = 5;
  SensorSuite s(1, n, sp, SensorSeeds::from_seed(2));
  WorldBuffers tr(n);
  for (int i = 0; i < 4; ++i) tr.p[2 * i] = tr.p_prev[2 * i] = 10.0 * i;
  tr.p[8] = tr.p_prev[8] = 500.0;  // agent 4 out of radio range
  AgentOutputBuffers o(n);
  std::size_t total = 0;
  for (int k = 1; k <= 200; ++k) {
    for (double& x : tr.v_send) x = k;
    s.sense(tr.view(0.1 * (k - 1), 0.1 * k), o.out());
    const CommRows& c = s.comm();
    for (std::size_t q = 0; q < c.size(); ++q) {
      // Sent in period s (payload s), stamped with the payload's time t_{s-1}; sent in
      // (t_{s-1}, t_s] and 0.15 s on the way, it arrives in period s + 1 or s + 2.
      const double sent = c.v[2 * q];
      EXPECT_EQ(c.t[q], 0.1 * (sent - 1.0));
      EXPECT_TRUE(k - sent == 1.0 || k - sent == 2.0) << "sent " << sent << ", k " << k;
      EXPECT_NE(c.sender[q], c.receiver[q]);
      EXPECT_LT(c.sender[q], 4);
      EXPECT_LT(c.receiver[q], 4);
    }
    total += c.size();
  }
  // 4 senders x 3 receivers x 10 Hz x 20 s, a quarter lost (sd ~ 15)
  EXPECT_NEAR(static_cast<double>(total), 4 * 3 * 200 * 0.75, 0.05 * 1800);
}

TEST(SensorSuiteTest, UvdarRowsSortedAndStampedInsideThePeriod) {
  SensorParams sp;
  const int n = 3000;  // one large world: the cell list keeps this cheap
  SensorSuite s(1, n, sp, SensorSeeds::from_seed(3));
  WorldBuffers tr(n);
  Rng r(9);
  for (int i = 0; i < n; ++i) {
    tr.p_prev[2 * i] = r.uniform(0, 700);
    tr.p_prev[2 * i + 1] = r.uniform(0, 700);
    tr.p[2 * i] = tr.p_prev[2 * i] + 0.5;
    tr.p[2 * i + 1] = tr.p_prev[2 * i + 1];
  }
  AgentOutputBuffers o(n);
  s.sense(tr.view(0.0, 0.1), o.out());
  const UvdarRows& u = s.uvdar();
  ASSERT_GT(u.size(), 1000u);
  for (std::size_t k = 0; k < u.size(); ++k) {
    EXPECT_NE(u.observer[k], u.observed[k]);
    EXPECT_GT(u.t[k], 0.0);
    EXPECT_LE(u.t[k], 0.1);
    if (k > 0) {
      const bool ordered =
          u.observer[k - 1] < u.observer[k] ||
          (u.observer[k - 1] == u.observer[k] &&
           (u.t[k - 1] < u.t[k] || (u.t[k - 1] == u.t[k] && u.observed[k - 1] < u.observed[k])));
      EXPECT_TRUE(ordered) << k;
    }
  }
}

TEST(SensorSuiteTest, ReleasedRowsEqualTheRowsOfASuiteThatKeepsThem) {
  // release_rows hands the buffers over and the next period regrows them without
  // zero-filling: the rows must be those of a twin suite that never releases, period by period
  SensorParams sp;
  sp.comm.enabled = true;
  sp.comm.max_range = 40.0;
  const int b = 2, n = 30;
  const auto bn = static_cast<std::size_t>(b * n);
  SensorSuite kept(b, n, sp, SensorSeeds::from_seed(5)),
      released(b, n, sp, SensorSeeds::from_seed(5));
  WorldBuffers tr(bn);
  Rng r(13);
  for (std::size_t a = 0; a < bn; ++a) {
    tr.p[2 * a] = r.uniform(0, 60);
    tr.p[2 * a + 1] = r.uniform(0, 60);
  }
  AgentOutputBuffers o1(bn), o2(bn);
  std::size_t total = 0;
  for (int k = 0; k < 12; ++k) {
    tr.p_prev = tr.p;
    for (std::size_t a = 0; a < bn; ++a) {
      tr.v[2 * a] = tr.v_send[2 * a] = r.uniform(-3, 3);
      tr.p[2 * a] += 0.1 * tr.v[2 * a];
    }
    kept.sense(tr.view(0.1 * k, 0.1 * (k + 1)), o1.out());
    released.sense(tr.view(0.1 * k, 0.1 * (k + 1)), o2.out());
    UvdarRows u;
    CommRows c;
    released.release_rows(u, c);
    EXPECT_EQ(released.uvdar().size(), 0u);
    EXPECT_EQ(released.comm().size(), 0u);
    const UvdarRows& ku = kept.uvdar();
    const CommRows& kc = kept.comm();
    ASSERT_EQ(u.size(), ku.size());
    ASSERT_EQ(c.size(), kc.size());
    for (std::size_t q = 0; q < u.size(); ++q) {
      EXPECT_EQ(u.world[q], ku.world[q]);
      EXPECT_EQ(u.observer[q], ku.observer[q]);
      EXPECT_EQ(u.observed[q], ku.observed[q]);
      EXPECT_EQ(u.t[q], ku.t[q]);
      for (int d = 0; d < 2; ++d) EXPECT_EQ(u.z[2 * q + d], ku.z[2 * q + d]);
      for (int d = 0; d < 4; ++d) EXPECT_EQ(u.R[4 * q + d], ku.R[4 * q + d]);
    }
    for (std::size_t q = 0; q < c.size(); ++q) {
      EXPECT_EQ(c.world[q], kc.world[q]);
      EXPECT_EQ(c.receiver[q], kc.receiver[q]);
      EXPECT_EQ(c.sender[q], kc.sender[q]);
      EXPECT_EQ(c.t[q], kc.t[q]);
      for (int d = 0; d < 2; ++d) EXPECT_EQ(c.v[2 * q + d], kc.v[2 * q + d]);
    }
    total += u.size() + c.size();
  }
  EXPECT_GT(total, 1000u);  // the scene produced rows to compare
}

TEST(SensorSuiteTest, BadParamsNameTheField) {
  const auto message = [](SensorParams p) {
    try {
      SensorSuite s(1, 2, p, SensorSeeds{});
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  // One bad field at a time on default params, and the prefix its error must start with.
  const std::vector<std::pair<std::function<void(SensorParams&)>, std::string>> cases = {
      {[](SensorParams& q) { q.uvdar.max_range = -1.0; }, "uvdar.max_range:"},
      {[](SensorParams& q) { q.uvdar.t_dof = 2.0; }, "uvdar.t_dof:"},
      {[](SensorParams& q) { q.vio.birth_fraction = 1.5; }, "vio.birth_fraction:"},
      {[](SensorParams& q) { q.comm.p_loss = std::nan(""); }, "comm.p_loss:"},
      {[](SensorParams& q) { q.imu.rate_hz = 0.0; }, "imu.rate_hz:"},
      {[](SensorParams& q) { q.target.sigma0 = 0.0; }, "target_sensor.sigma0:"},
  };
  for (const auto& [spoil, prefix] : cases) {
    SensorParams p;
    spoil(p);
    EXPECT_EQ(message(p).rfind(prefix, 0), 0u) << prefix << " got: " << message(p);
  }
}

}  // namespace
}  // namespace swarmfly
