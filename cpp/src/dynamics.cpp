#include "swarmfly/dynamics.hpp"

#include <algorithm>
#include <cmath>

#include "swarmfly/check.hpp"

namespace swarmfly {

void DynamicsParams::validate() const {
  check_positive("dynamics.v_max", v_max);
  check_positive("dynamics.a_max", a_max);
  check_positive("dynamics.heading_rate_max", heading_rate_max);
  if (substeps < 1) fail("dynamics.substeps", "must be >= 1, got " + std::to_string(substeps));
  check_nonnegative("dynamics.gust_sigma", gust_sigma);
  check_positive("dynamics.gust_tau", gust_tau);
}

double wrap_angle_numpy(double a) {
  constexpr double pi = 3.141592653589793;
  constexpr double two_pi = 2.0 * pi;
  // NumPy's float remainder: fmod, moved to the divisor's sign (npy_divmod). For x = a + pi
  // in [0, 2 pi), fmod(x, 2 pi) is x exactly (fmod is exact), so the call is skipped there,
  // where a heading and a heading error nearly always are.
  const double x = a + pi;
  if (x >= 0.0 && x < two_pi) return x - pi;  // x = +0 included: m = 0 below as well
  double m = std::fmod(x, two_pi);
  if (m != 0.0) {
    if (m < 0.0) m += two_pi;
  } else {
    m = 0.0;  // copysign(0, divisor)
  }
  return m - pi;
}

namespace {

// Scale (x, y) to norm ``limit`` when it is longer (NumPy reference: _clip_norm).
inline void clip_norm(double& x, double& y, double limit) {
  const double n2 = x * x + y * y;
  if (n2 > limit * limit) {
    const double s = std::min(1.0, limit / std::max(std::sqrt(n2), 1e-300));
    x *= s;
    y *= s;
  }
}

}  // namespace

void step_dynamics(const DynamicsParams& prm, std::size_t n, double dt, const double* v_cmd,
                   const double* heading_cmd, const double* tau, const double* gust_noise,
                   DynamicsState s) {
  const DynamicsStart from{s.p, s.v, s.u, s.gust, s.heading};
  step_dynamics(prm, n, dt, v_cmd, heading_cmd, tau, nullptr, gust_noise, from, s);
}

void dynamics_decay(const DynamicsParams& prm, std::size_t n, double dt, const double* tau,
                    double* out) {
  const double h = dt / prm.substeps;
  for (std::size_t k = 0; k < n; ++k) out[k] = std::exp(-h / tau[k]);
}

void step_dynamics(const DynamicsParams& prm, std::size_t n, double dt, const double* v_cmd,
                   const double* heading_cmd, const double* tau, const double* decay,
                   const double* gust_noise, const DynamicsStart& from, DynamicsState s) {
  // The params as the binding checks them (a C++ caller's gust_tau = -1 had flown to NaN,
  // substeps = 0 divided by zero), and dt within the filters' time bound (1e308 was taken).
  prm.validate();
  if (!(dt > 0.0) || !std::isfinite(dt)) fail("dt", "must be finite and > 0, got " + fmt(dt));
  check_period("dt", dt);
  const double h = dt / prm.substeps;
  const bool gusty = prm.gust_sigma > 0.0;
  if (gusty && gust_noise == nullptr) fail("gust_noise", "required when gust_sigma > 0");
  const double phi = gusty ? std::exp(-h / prm.gust_tau) : 0.0;
  const double q = gusty ? prm.gust_sigma * std::sqrt(1.0 - phi * phi) : 0.0;
  const double dpsi_max = prm.heading_rate_max * h;
  for (std::size_t k = 0; k < n; ++k) {  // check everything before changing anything
    if (!std::isfinite(v_cmd[2 * k]) || !std::isfinite(v_cmd[2 * k + 1]))
      fail("v_cmd", "must be finite, agent " + std::to_string(k) + " is not");
    if (std::isinf(heading_cmd[k]))
      fail("heading_cmd", "must be finite or NaN, agent " + std::to_string(k) + " is inf");
    if (!(tau[k] > 0.0)) fail("tau", "must be > 0, agent " + std::to_string(k) + " is not");
    if (decay != nullptr && !(decay[k] >= 0.0 && decay[k] <= 1.0))
      fail("decay", "must be in [0, 1], agent " + std::to_string(k) + " is not");
  }
  for (std::size_t k = 0; k < n; ++k) {
    double vcx = v_cmd[2 * k], vcy = v_cmd[2 * k + 1];
    clip_norm(vcx, vcy, prm.v_max);
    const double ed = decay != nullptr ? decay[k] : std::exp(-h / tau[k]);
    double px = from.p[2 * k], py = from.p[2 * k + 1];
    double vx = from.v[2 * k], vy = from.v[2 * k + 1];
    double ux = from.u[2 * k], uy = from.u[2 * k + 1];
    double gx = from.gust[2 * k], gy = from.gust[2 * k + 1];
    double psi = from.heading[k];
    const double v0x = vx, v0y = vy;
    const double hc = std::isnan(heading_cmd[k]) ? psi : heading_cmd[k];
    for (int sub = 0; sub < prm.substeps; ++sub) {
      const double unx = vcx + (ux - vcx) * ed, uny = vcy + (uy - vcy) * ed;
      double dux = unx - ux, duy = uny - uy;
      clip_norm(dux, duy, prm.a_max * h);
      ux += dux;
      uy += duy;
      clip_norm(ux, uy, prm.v_max);
      double vnx = ux, vny = uy;
      if (gusty) {
        const double* z = gust_noise + 2 * (static_cast<std::size_t>(sub) * n + k);
        gx = phi * gx + q * z[0];
        gy = phi * gy + q * z[1];
        vnx = ux + gx;
        vny = uy + gy;
      }
      px += 0.5 * (vx + vnx) * h;
      py += 0.5 * (vy + vny) * h;
      vx = vnx;
      vy = vny;
      const double dpsi = std::clamp(wrap_angle_numpy(hc - psi), -dpsi_max, dpsi_max);
      psi = wrap_angle_numpy(psi + dpsi);
    }
    s.p[2 * k] = px;
    s.p[2 * k + 1] = py;
    s.v[2 * k] = vx;
    s.v[2 * k + 1] = vy;
    s.u[2 * k] = ux;
    s.u[2 * k + 1] = uy;
    s.gust[2 * k] = gx;
    s.gust[2 * k + 1] = gy;
    s.heading[k] = psi;
    s.acc_mean[2 * k] = (vx - v0x) / dt;
    s.acc_mean[2 * k + 1] = (vy - v0y) / dt;
  }
}

}  // namespace swarmfly
