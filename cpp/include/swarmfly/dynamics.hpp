// Kinematic UAV dynamics of the simulation (swarmfly.sim.World): one control period of B x N
// UAVs integrated in place of the NumPy loop, which stays as the reference
// (swarmfly/reference/world.py). Pure function over flat arrays; no randomness of its own:
// the disturbance's unit normals are drawn by the caller (the world's NumPy generator), so a
// seed fixes every run exactly as before.
#pragma once

#include <cstddef>

namespace swarmfly {

/// Parameters of the first-order velocity response with limits (DynamicsParams in Python).
struct DynamicsParams {
  double v_max = 8.0;                            ///< speed limit [m/s]
  double a_max = 4.0;                            ///< limit on the response's change [m/s^2]
  double heading_rate_max = 1.5707963267948966;  ///< [rad/s]
  int substeps = 1;                              ///< integration substeps per period
  double gust_sigma = 0.3;                       ///< stationary sigma of the disturbance [m/s]
  double gust_tau = 2.0;                         ///< correlation time of the disturbance [s]
  void validate() const;
};

/// Views of the B x N world state (row-major, agent-major: agent k at [2k, 2k+1]).
struct DynamicsState {
  double* p;         ///< (n, 2) position [m]
  double* v;         ///< (n, 2) velocity = response + disturbance [m/s]
  double* u;         ///< (n, 2) first-order response [m/s]
  double* gust;      ///< (n, 2) Gauss-Markov disturbance [m/s]
  double* heading;   ///< (n,) heading [rad]
  double* acc_mean;  ///< (n, 2) output: mean acceleration over the period [m/s^2]
};

/// The state a period starts from, read only (DynamicsState's first five arrays).
struct DynamicsStart {
  const double* p;
  const double* v;
  const double* u;
  const double* gust;
  const double* heading;
};

/// Advance ``n`` UAVs by one period ``dt`` (> 0) under ``v_cmd`` (n, 2, finite) and
/// ``heading_cmd`` (n,; NaN keeps the heading), each with its own time constant ``tau``
/// (n,). ``gust_noise`` holds ``substeps * n * 2`` unit normals (substep-major), or is null
/// when ``gust_sigma == 0``. Same arithmetic, in the same order, as the NumPy reference:
/// per substep ``h``: ``u* = v_c + (u - v_c) exp(-h / tau)``, its change clipped to
/// ``a_max h``, its speed to ``v_max``; ``v = u + gust``; position by the trapezoid rule;
/// heading toward its command by at most ``heading_rate_max h``.
void step_dynamics(const DynamicsParams& params, std::size_t n, double dt, const double* v_cmd,
                   const double* heading_cmd, const double* tau, const double* gust_noise,
                   DynamicsState state);

/// The same period from ``from`` into ``to`` (other arrays, or the same: each agent is read
/// before it is written). ``decay``: ``exp(-h / tau)`` per UAV for this ``dt``
/// (dynamics_decay, values in [0, 1]), or null to compute it here; the exponential of a
/// UAV's fixed time constant is the same every period, so a caller stepping with one ``dt``
/// computes it once.
void step_dynamics(const DynamicsParams& params, std::size_t n, double dt, const double* v_cmd,
                   const double* heading_cmd, const double* tau, const double* decay,
                   const double* gust_noise, const DynamicsStart& from, DynamicsState to);

/// ``out[k] = exp(-h / tau[k])``, ``h = dt / substeps``: step_dynamics' per-UAV decay of the
/// velocity response (the same expression, so the same bits).
void dynamics_decay(const DynamicsParams& params, std::size_t n, double dt, const double* tau,
                    double* out);

/// Wrap an angle to [-pi, pi) exactly as NumPy's ``(a + pi) % (2 pi) - pi``.
double wrap_angle_numpy(double a);

}  // namespace swarmfly
