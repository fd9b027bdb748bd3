// Kinematic dynamics kernel: the out-of-place, precomputed-decay entry and the wrap fast path
// against the plain in-place kernel and NumPy's remainder formula, bit for bit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "swarmfly/dynamics.hpp"

namespace swarmfly {
namespace {

constexpr double kPi = 3.141592653589793;

std::uint64_t bits(double x) {
  std::uint64_t b = 0;
  std::memcpy(&b, &x, sizeof b);
  return b;
}

/// NumPy's (a + pi) % (2 pi) - pi, always through fmod (the kernel's formula before its
/// fast path).
double wrap_by_fmod(double a) {
  double m = std::fmod(a + kPi, 2.0 * kPi);
  if (m != 0.0) {
    if (m < 0.0) m += 2.0 * kPi;
  } else {
    m = 0.0;
  }
  return m - kPi;
}

TEST(Dynamics, WrapAngleEqualsTheFmodFormulaBitForBit) {
  std::vector<double> a = {0.0,
                           -0.0,
                           kPi,
                           -kPi,
                           2.0 * kPi,
                           -2.0 * kPi,
                           std::nextafter(kPi, 0.0),
                           std::nextafter(kPi, 4.0),
                           std::nextafter(-kPi, 0.0),
                           std::nextafter(-kPi, -4.0),
                           1e300,
                           -1e300,
                           1e-300,
                           std::numeric_limits<double>::quiet_NaN()};
  std::mt19937_64 g(3);
  std::uniform_real_distribution<double> wide(-20.0, 20.0), near(-1e-12, 1e-12);
  for (int k = 0; k < 20000; ++k) a.push_back(wide(g));
  for (int k = 0; k < 2000; ++k) {  // around the ends of the fast path's interval
    a.push_back(kPi + near(g));
    a.push_back(-kPi + near(g));
  }
  for (const double x : a) {
    const double want = wrap_by_fmod(x), got = wrap_angle_numpy(x);
    if (std::isnan(want))
      EXPECT_TRUE(std::isnan(got)) << x;
    else
      EXPECT_EQ(bits(got), bits(want)) << x;
  }
}

struct State {
  std::vector<double> p, v, u, gust, heading, acc;
  explicit State(std::size_t n)
      : p(2 * n), v(2 * n), u(2 * n), gust(2 * n), heading(n), acc(2 * n) {}
  DynamicsState view() {
    return {p.data(), v.data(), u.data(), gust.data(), heading.data(), acc.data()};
  }
};

TEST(Dynamics, OutOfPlaceWithPrecomputedDecayEqualsInPlaceBitForBit) {
  for (const int substeps : {1, 3}) {
    DynamicsParams prm;
    prm.v_max = 4.0;
    prm.a_max = 3.0;
    prm.heading_rate_max = 1.0;
    prm.substeps = substeps;
    const std::size_t n = 40;
    std::mt19937_64 g(11 + static_cast<unsigned>(substeps));
    std::normal_distribution<double> nrm(0.0, 1.0);
    std::uniform_real_distribution<double> ang(-4.0, 4.0), tau_d(0.2, 1.0);
    State plain(n), out(n);
    std::vector<double> tau(n), decay(n);
    for (std::size_t k = 0; k < n; ++k) {
      tau[k] = tau_d(g);
      plain.heading[k] = ang(g);
      for (int d = 0; d < 2; ++d) plain.p[2 * k + d] = 10.0 * nrm(g);
    }
    const double dt = 0.1;
    dynamics_decay(prm, n, dt, tau.data(), decay.data());
    for (int step = 0; step < 30; ++step) {
      std::vector<double> vc(2 * n), hc(n), noise(2 * n * static_cast<std::size_t>(substeps));
      for (double& x : vc) x = 4.0 * nrm(g);  // often beyond v_max and a_max dt
      for (double& x : hc) x = ang(g);        // heading errors beyond pi: the fmod path
      hc[static_cast<std::size_t>(step) % n] = std::numeric_limits<double>::quiet_NaN();
      for (double& x : noise) x = nrm(g);
      const State start = plain;  // the out-of-place call reads this, writes `out`
      step_dynamics(prm, n, dt, vc.data(), hc.data(), tau.data(), noise.data(), plain.view());
      const DynamicsStart from{start.p.data(), start.v.data(), start.u.data(), start.gust.data(),
                               start.heading.data()};
      step_dynamics(prm, n, dt, vc.data(), hc.data(), tau.data(), decay.data(), noise.data(), from,
                    out.view());
      const std::vector<const std::vector<double>*> want = {&plain.p,       &plain.v,
                                                            &plain.u,       &plain.gust,
                                                            &plain.heading, &plain.acc},
                                                    got = {&out.p,    &out.v,       &out.u,
                                                           &out.gust, &out.heading, &out.acc};
      for (std::size_t f = 0; f < want.size(); ++f)
        for (std::size_t k = 0; k < want[f]->size(); ++k)
          ASSERT_EQ(bits((*got[f])[k]), bits((*want[f])[k])) << "field " << f << " entry " << k;
    }
  }
}

TEST(Dynamics, DecayOutsideTheUnitIntervalIsRefusedBeforeAnyChange) {
  DynamicsParams prm;
  prm.gust_sigma = 0.0;
  State s(2);
  s.p = {1.0, 2.0, 3.0, 4.0};
  const std::vector<double> vc = {1.0, 0.0, 0.0, 1.0}, hc = {0.0, 0.0}, tau = {0.5, 0.5};
  const std::vector<double> decay = {0.8, 1.5};
  const State start = s;
  const DynamicsStart from{start.p.data(), start.v.data(), start.u.data(), start.gust.data(),
                           start.heading.data()};
  try {
    step_dynamics(prm, 2, 0.1, vc.data(), hc.data(), tau.data(), decay.data(), nullptr, from,
                  s.view());
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()).rfind("decay:", 0), 0u) << e.what();
  }
  EXPECT_EQ(s.p, start.p);
}

}  // namespace
}  // namespace swarmfly
