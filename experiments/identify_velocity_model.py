"""Identify q1, q2 of eq:ve the way the paper did: fly velocity profiles, fit offline.

A small self-contained kinematic loop: ``n`` UAVs with a continuous first-order velocity
response (time constant ``tau``, integrated exactly over ``substeps`` per control period,
plus Gaussian velocity disturbances) fly the paper's flocking controller (eq:control) with
the controller's acceleration limit toward a goal, for several velocity profiles: desired
group speeds ``v_D`` and goal directions that change during the flight. Every UAV's
(v_e, v_d) series is recorded at the control period, with ``v_d[k]`` the command in force
during (k-1, k]; all series are fitted together by :func:`swarmfly.fit_first_order`.

For a pure first-order response q1 = exp(-dt / tau) and q2 = 1 - q1; the acceleration limit
and the disturbances are what the least-squares residuals show.

Run: ``python experiments/identify_velocity_model.py [--short] [--tau 0.5] [--seed 0]``
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import swarmfly


@dataclass
class LoopConfig:
    """The kinematic loop: plant, control period, swarm."""

    n_uavs: int = 5
    dt: float = 0.1  #: control period [s]
    tau: float = 0.5  #: first-order velocity time constant [s]
    substeps: int = 10  #: exact integration substeps per period
    disturbance: float = 0.05  #: std of the velocity disturbance per sqrt(s) [m/s/sqrt(s)]
    spacing: float = 13.0  #: initial lattice spacing [m]


def initial_positions(n: int, spacing: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """A jittered triangular lattice of n UAVs (world frame) [m]."""
    cols = max(2, math.ceil(math.sqrt(n)))
    k = np.arange(n)
    r, c = k // cols, k % cols
    x = np.stack([spacing * (c + 0.5 * (r % 2)), spacing * 0.866 * r], axis=1)
    return x + rng.normal(0.0, 1.0, size=(n, 2))


def commands(
    controller: swarmfly.FlockingController,
    x: NDArray[np.float64],
    v: NDArray[np.float64],
    goal: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Every UAV's eq:control command from the exact relative states of all others."""
    n = x.shape[0]
    ii, jj = np.nonzero(~np.eye(n, dtype=bool))
    out = controller.command(
        ii, x[jj] - x[ii], v[jj] - v[ii], goal_rel=goal[None, :] - x, obs_id=jj
    )
    return out.v_d


def plant_step(
    v: NDArray[np.float64],
    x: NDArray[np.float64],
    cmd: NDArray[np.float64],
    cfg: LoopConfig,
    rng: np.random.Generator,
) -> None:
    """Advance the first-order response over one control period in place (exact per substep)."""
    h = cfg.dt / cfg.substeps
    ed = math.exp(-h / cfg.tau)
    for _ in range(cfg.substeps):
        v_new = cmd + (v - cmd) * ed + cfg.disturbance * math.sqrt(h) * rng.normal(size=v.shape)
        x += 0.5 * h * (v + v_new)
        v[:] = v_new


def fly_profile(
    cfg: LoopConfig,
    v_D: float,
    headings_deg: list[float],
    seconds: float,
    rng: np.random.Generator,
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """Fly one profile: the goal direction switches through ``headings_deg`` evenly in time.

    Returns per UAV the (v_e, v_d) series, each (K, 2).
    """
    fp = swarmfly.FlockingParams(v_D=v_D)
    controller = swarmfly.FlockingController(fp)
    n = cfg.n_uavs
    x = initial_positions(n, cfg.spacing, rng)
    v = np.zeros((n, 2))
    steps = round(seconds / cfg.dt)
    per_leg = max(1, steps // len(headings_deg))
    ve_log = np.zeros((steps + 1, n, 2))
    vd_log = np.zeros((steps + 1, n, 2))
    ve_log[0] = v
    cmd_prev = np.zeros((n, 2))
    for k in range(steps):
        leg = min(k // per_leg, len(headings_deg) - 1)
        th = math.radians(headings_deg[leg])
        goal = x.mean(axis=0) + 1000.0 * np.array([math.cos(th), math.sin(th)])
        raw = commands(controller, x, v, goal)
        cmd = swarmfly.limit_acceleration(fp, cmd_prev, raw, cfg.dt)
        plant_step(v, x, cmd, cfg, rng)
        cmd_prev = cmd
        ve_log[k + 1] = v
        vd_log[k + 1] = cmd
    return [ve_log[:, a] for a in range(n)], [vd_log[:, a] for a in range(n)]


PROFILES: list[tuple[float, list[float], float]] = [
    # (v_D [m/s], goal headings [deg] in sequence, duration [s])
    (1.0, [0.0, 90.0, 200.0], 30.0),
    (2.5, [45.0, -60.0, 160.0, 10.0], 40.0),
    (5.0, [0.0, 120.0, -100.0], 40.0),
    (7.0, [30.0, 210.0], 30.0),
]


def identify(cfg: LoopConfig, seed: int, short: bool = False) -> tuple[swarmfly.FirstOrderFit, int]:
    """Fly every profile and fit eq:ve over all UAVs' series. Returns the fit and #series."""
    rng = np.random.default_rng(seed)
    ve_all: list[NDArray[np.float64]] = []
    vd_all: list[NDArray[np.float64]] = []
    for v_D, headings, seconds in PROFILES:
        ve, vd = fly_profile(cfg, v_D, headings, seconds / (4.0 if short else 1.0), rng)
        ve_all += ve
        vd_all += vd
    return swarmfly.fit_first_order(ve_all, vd_all), len(ve_all)


def main(argv: list[str] | None = None) -> swarmfly.FirstOrderFit:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", action="store_true", help="quarter-length profiles (tests)")
    ap.add_argument("--tau", type=float, default=0.5, help="velocity time constant, (0, 10] s")
    ap.add_argument("--dt", type=float, default=0.1, help="control period, [0.001, 1] s")
    ap.add_argument("--disturbance", type=float, default=0.05, help="[0, 10] m/s/sqrt(s)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    for opt, value, lo in (
        ("--tau", a.tau, None),
        ("--dt", a.dt, None),
        ("--disturbance", a.disturbance, 0.0),
    ):
        if not math.isfinite(value) or (value <= 0 if lo is None else value < lo):
            ap.error(f"{opt}: must be finite and {'> 0' if lo is None else '>= 0'}, got {value}")
    # A control period and a plant a first-order fit can see (--dt 50 outlasted the
    # profiles, "too short"; --dt 1e-9 asked for 559 GiB; --disturbance 1e200 overflowed).
    for opt, value, lo, hi in (
        ("--tau", a.tau, 0.0, 10.0),
        ("--dt", a.dt, 1e-3, 1.0),
        ("--disturbance", a.disturbance, 0.0, 10.0),
    ):
        if not lo <= value <= hi:
            ap.error(f"{opt}: must be in [{lo:g}, {hi:g}], got {value}")
    if a.seed < 0:
        ap.error(f"--seed: must be >= 0 (a NumPy seed), got {a.seed}")
    cfg = LoopConfig(tau=a.tau, dt=a.dt, disturbance=a.disturbance)
    fit, n_series = identify(cfg, a.seed, a.short)
    q1_true = math.exp(-cfg.dt / cfg.tau)
    print(
        f"profiles: {len(PROFILES)}, UAVs: {cfg.n_uavs}, series: {n_series}, "
        f"equations: {fit.n_equations}"
    )
    print(
        f"plant: tau = {cfg.tau} s, dt = {cfg.dt} s -> pure first order q1 = "
        f"exp(-dt/tau) = {q1_true:.6f}, q2 = {1 - q1_true:.6f}"
    )
    print(f"q1 = {fit.q1:.6f} +- {fit.q1_std:.2g}   (closed form {fit.q1_closed_form:.6f})")
    print(f"q2 = {fit.q2:.6f} +- {fit.q2_std:.2g}   (closed form {fit.q2_closed_form:.6f})")
    print(f"DC gain q2/(1-q1) = {fit.dc_gain:.6f}")
    print(
        f"residuals [m/s]: rms {fit.residual_rms:.4g} (x {fit.residual_rms_x:.4g}, "
        f"y {fit.residual_rms_y:.4g}), mean {fit.residual_mean:.3g}, "
        f"max |r| {fit.residual_max_abs:.4g}; R^2 = {fit.r_squared:.6f}"
    )
    print(
        f"ceres: {fit.ceres_termination} after {fit.ceres_iterations} iterations; "
        f"|ceres - closed form| = {abs(fit.q1 - fit.q1_closed_form):.2g}, "
        f"{abs(fit.q2 - fit.q2_closed_form):.2g}"
    )
    return fit


if __name__ == "__main__":
    main()
