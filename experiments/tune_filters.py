"""Tune the neighbour filter's Q and R on simulated UVDAR data (sec. II-A of the paper).

The paper set Q and R "using the NEES metric on the data obtained in the statistically
processed real-world experiments". This script does the same on simulated data: Monte
Carlo runs of a neighbour flying around the observer at the swarm's spacing, measured by
the UVDAR model of the simulation (``swarmfly.sim.sensors.Uvdar``: distance-dependent,
non-Gaussian, with dropouts and false detections; a local stand-in with the same
interface is used when the simulation package is not installed). It tunes from a
deliberately wrong start, prints a before/after table on held-out runs, and saves a plot
of the average NEES over time with the two-sided 95 % chi-square band.

Usage::

    python experiments/tune_filters.py            # full run (~10 s)
    python experiments/tune_filters.py --quick    # the short run the tests execute
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

import swarmfly as sf
from swarmfly.sweep import check_out_path

# ---- the sensor: the simulation's UVDAR model, or a stand-in with its interface -----------


@dataclass
class StandInUvdarParams:
    """Parameters of the stand-in UVDAR model (numbers from DESIGN.md's sensor facts)."""

    rate_hz: float = 10.0
    fov_deg: float = 320.0
    max_range: float = 25.0
    p_marker_miss: float = 0.05
    p_dropout: float = 0.05
    p_false: float = 0.01
    radial_3: float = 0.10  #: radial sigma / distance with 3 markers seen
    lateral_3: float = 0.012  #: lateral sigma / distance with 3 markers
    radial_2: float = 0.20  #: radial sigma / distance with 2 markers
    lateral_2_m: float = 0.4  #: lateral sigma [m] with 2 markers
    tail_dof: float = 3.0  #: Student-t degrees of freedom of the noise (heavy tails)


class StandInUvdar:
    """Distance-dependent, heavy-tailed UVDAR stand-in with the interface of contract C2.

    Radial and lateral errors grow with distance (0.10 d and 0.012 d with three markers,
    0.20 d and 0.4 m with two), are Student-t distributed, and the sensor claims the
    three-marker covariance whatever it saw: the claimed R is wrong in shape and scale,
    which is what a tuner has to correct.
    """

    def __init__(self, params: StandInUvdarParams, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng

    def measure(
        self, rel: NDArray[np.float64], heading: NDArray[np.float64]
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
        p, g = self.params, self.rng
        m = rel.shape[0]
        d = np.linalg.norm(rel, axis=1)
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        off = np.angle(np.exp(1j * (bearing - heading)))
        visible = (d <= p.max_range) & (np.abs(off) <= np.deg2rad(p.fov_deg) / 2)
        visible &= g.random(m) >= p.p_dropout
        markers = 3 - (g.random((m, 2)) < p.p_marker_miss).sum(axis=1)
        sr = np.where(markers == 3, p.radial_3 * d, p.radial_2 * d)
        sl = np.where(markers == 3, p.lateral_3 * d, p.lateral_2_m)
        t = g.standard_t(p.tail_dof, (m, 2)) * np.sqrt((p.tail_dof - 2) / p.tail_dof)
        radial = np.stack([np.cos(bearing), np.sin(bearing)], axis=1)
        lateral = np.stack([-radial[:, 1], radial[:, 0]], axis=1)
        z = rel + radial * (sr * t[:, 0])[:, None] + lateral * (sl * t[:, 1])[:, None]
        false = np.asarray(g.random(m) < p.p_false)
        z[false] = rel[false] + g.normal(0.0, 3.0, (int(false.sum()), 2))
        # Claimed covariance: the three-marker model at the measured distance.
        dm = np.linalg.norm(z, axis=1)
        R = (p.radial_3 * dm)[:, None, None] ** 2 * np.einsum("ni,nj->nij", radial, radial) + (
            p.lateral_3 * dm
        )[:, None, None] ** 2 * np.einsum("ni,nj->nij", lateral, lateral)
        R += 1e-4 * np.eye(2)
        z[~visible] = np.nan
        R[~visible] = np.nan
        return visible, z, R


def make_sensor(rng: np.random.Generator) -> tuple[Any, str]:
    """The simulation's UVDAR model when available (contract C2), else the stand-in."""
    try:
        from swarmfly.sim.sensors import Uvdar, UvdarParams
    except ImportError:
        return StandInUvdar(StandInUvdarParams(), rng), "stand-in (swarmfly.sim.sensors missing)"
    # The simulation's defaults with its heavy-tailed option on: distance-dependent,
    # Student-t, marker regimes, dropouts, false detections.
    return Uvdar(
        UvdarParams(non_gaussian=True), rng
    ), "swarmfly.sim.sensors.Uvdar (non_gaussian=True)"


# ---- the runs -----------------------------------------------------------------------------


def make_uvdar_runs(
    n_runs: int, n_steps: int, seed: int, dt: float = 0.1, yaw_rate_sigma: float = 0.1
) -> tuple[sf.TuningLog, NDArray[np.float64], str]:
    """Monte Carlo runs of one neighbour around a hovering-and-turning observer.

    The relative motion is smooth and bounded (an Ornstein-Uhlenbeck acceleration with a
    weak spring towards a random spot 8-15 m away, the swarm's spacing), so the filter's
    constant-acceleration model is only approximately right. Every run starts at its
    first UVDAR detection (the track is created from it) and lasts ``n_steps`` rows of
    the 10 Hz grid; rows without a detection are prediction-only rows. Each observer turns
    at a constant rate drawn from N(0, ``yaw_rate_sigma``^2) [rad/s].
    """
    rng = np.random.default_rng(seed)
    sensor, name = make_sensor(rng)
    extra = 30
    total = n_steps + extra
    home = rng.uniform(8.0, 15.0, n_runs)[:, None] * _unit(rng.uniform(-np.pi, np.pi, n_runs))
    p = home + rng.normal(0.0, 1.0, (n_runs, 2))
    v = rng.normal(0.0, 1.0, (n_runs, 2))
    a = np.zeros((n_runs, 2))
    heading = rng.uniform(-np.pi, np.pi, n_runs)
    yaw_rate = rng.normal(0.0, yaw_rate_sigma, n_runs)  # turning: blind-spot gaps happen
    truth = np.empty((n_runs, total, 6))
    vis = np.empty((n_runs, total), dtype=bool)
    z = np.empty((n_runs, total, 2))
    R = np.empty((n_runs, total, 2, 2))
    tc = 2.0  # correlation time of the acceleration [s]
    for k in range(total):
        if k > 0:
            a = a * np.exp(-dt / tc) + rng.normal(0.0, 0.6 * np.sqrt(2 * dt / tc), (n_runs, 2))
            a_tot = a - 0.05 * (p - home) - 0.1 * v
            p = p + dt * v + 0.5 * dt * dt * a_tot
            v = v + dt * a_tot
            heading = heading + yaw_rate * dt
        else:
            a_tot = a - 0.05 * (p - home) - 0.1 * v
        truth[:, k] = np.concatenate([p, v, a_tot], axis=1)
        vk, zk, Rk = sensor.measure(p, heading)
        vis[:, k], z[:, k], R[:, k] = vk, zk, Rk
    starts = np.array([int(np.argmax(row)) if row[: extra + 1].any() else -1 for row in vis])
    keep = np.flatnonzero(starts >= 0)
    rows = [np.arange(starts[i], starts[i] + n_steps) for i in keep]
    kind = np.stack([np.where(vis[i, r], 0, -1) for i, r in zip(keep, rows)])
    log = sf.TuningLog(
        t=np.tile(np.arange(n_steps) * dt, len(keep)),
        run=np.repeat(np.arange(len(keep)), n_steps),
        kind=kind.reshape(-1),
        z=np.concatenate([z[i, r] for i, r in zip(keep, rows)]),
        R=np.concatenate([R[i, r] for i, r in zip(keep, rows)]),
    )
    tr = np.concatenate([truth[i, r] for i, r in zip(keep, rows)])
    return log, tr, name


def _unit(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


# ---- the experiment -----------------------------------------------------------------------


@dataclass
class UvdarStudy:
    """The data and settings of :func:`run`: training and held-out runs, the bank's defaults
    (its Q with the claimed R), the deliberately wrong start, and the tuning options."""

    train: tuple[sf.TuningLog, NDArray[np.float64]]
    test: tuple[sf.TuningLog, NDArray[np.float64]]
    sensor: str
    n_steps: int
    defaults: sf.NoiseParams
    wrong: sf.NoiseParams
    options: dict[str, Any]

    def tune(self, mode: str = "nees", **changes: Any) -> sf.TuningResult:
        """Tune from the wrong start on the training runs (their truth in NEES mode only),
        with the study's options (``changes`` override)."""
        truth = self.train[1] if mode == "nees" else None
        return sf.tune_neighbour_filter(
            self.train[0], truth, self.wrong, mode=mode, **(self.options | changes)
        )

    def evaluate(
        self, params: sf.NoiseParams, r_model: Literal["diagonal", "scaled"] = "scaled"
    ) -> sf.ConsistencyStats:
        """Held-out statistics of ``params`` with the bank's gate and timeout."""
        o = self.options
        return sf.evaluate_consistency(
            *self.test,
            params,
            r_model=r_model,
            burn_in=o["burn_in"],
            gate_probability=o["gate_probability"],
            timeout=o["timeout"],
        )


def uvdar_study(quick: bool = False, seed: int = 2024, yaw_rate_sigma: float = 0.1) -> UvdarStudy:
    """Draw the runs of :func:`run` (``quick``: 40 / 60 runs of 120 steps, else 100 / 100 of
    300; runs without a detection dropped) and split them into training and held-out."""
    n_train, n_test, n_steps = (40, 60, 120) if quick else (100, 100, 300)
    log, truth, sensor = make_uvdar_runs(
        n_train + n_test, n_steps, seed, yaw_rate_sigma=yaw_rate_sigma
    )
    n = log.n_runs
    train, test = np.arange(min(n_train, n // 2)), np.arange(min(n_train, n // 2), n)
    bank = sf.NeighbourFilterParams()  # its Q, the claimed R, its gate and timeout, as flown
    defaults = sf.NoiseParams.from_filter_params(bank)
    return UvdarStudy(
        train=(log.select(train), truth[log.rows_of(train)]),
        test=(log.select(test), truth[log.rows_of(test)]),
        sensor=sensor,
        n_steps=n_steps,
        defaults=defaults,
        wrong=defaults.scaled(q=0.1, r=10.0),  # deliberately wrong start
        options=dict(
            r_model="scaled",
            burn_in=10,
            gate_probability=bank.gate_probability,
            timeout=bank.timeout,
            max_iterations=60 if quick else 100,
        ),
    )


def run(quick: bool = False, out: Path | str = "results", seed: int = 2024) -> dict[str, Any]:
    """Generate, tune, evaluate on held-out runs, plot. Returns the figures."""
    st = uvdar_study(quick, seed)
    lt, lh = st.train[0], st.test[0]
    sensor, defaults, wrong, burn_in = st.sensor, st.defaults, st.wrong, st.options["burn_in"]
    t0 = time.perf_counter()
    res_nees = st.tune("nees")
    t1 = time.perf_counter()
    res_nis = st.tune("nis")
    t2 = time.perf_counter()
    ev = st.evaluate
    rows = {
        "defaults (claimed R)": ev(defaults),
        "wrong start": ev(wrong),
        "tuned, NEES mode": ev(res_nees.params),
        "tuned, NIS mode": ev(res_nis.params),
    }
    print(f"UVDAR model: {sensor}")
    print(
        f"runs: {lt.n_runs} for tuning, {lh.n_runs} held out; {st.n_steps} steps of 0.1 s; "
        f"burn-in {burn_in} steps"
    )
    lo, hi = sf.chi2_interval(0.95, 6, lh.n_runs)
    print(f"95% interval of the average NEES over {lh.n_runs} runs: [{lo:.2f}, {hi:.2f}]")
    print(
        f"{'held-out runs':24s} {'mean NEES':>10s} {'NEES in':>8s} {'mean NIS':>9s} {'NIS in':>7s}"
    )
    for name, s in rows.items():
        print(
            f"{name:24s} {s.nees_mean:10.3f} {s.nees_fraction_inside:8.3f} "
            f"{s.nis_mean:9.3f} {s.nis_fraction_inside:7.3f}"
        )
    names = ["q_x", "q_y", "q_vx", "q_vy", "q_ax", "q_ay", "R scale x", "R scale y"]
    print(
        f"{'parameter':24s} {'defaults':>10s} {'start':>10s} {'NEES-tuned':>11s} {'NIS-tuned':>10s}"
    )
    for i, nm in enumerate(names):

        def val(p: sf.NoiseParams, i: int = i) -> float:
            return float(p.process_noise[i] if i < 6 else p.measurement_noise[0, i - 6])

        print(
            f"{nm:24s} {val(defaults):10.4g} {val(wrong):10.4g} {val(res_nees.params):11.4g} "
            f"{val(res_nis.params):10.4g}"
        )
    for nm, r, dt_s in (("NEES", res_nees, t1 - t0), ("NIS", res_nis, t2 - t1)):
        summ = r.summary
        print(
            f"Ceres ({nm} mode): {summ.termination}, {summ.iterations} iterations, cost "
            f"{summ.initial_cost:.4g} -> {summ.final_cost:.4g}, {dt_s:.1f} s"
            + (f"; at a bound of the search: {', '.join(r.at_bounds)}" if r.at_bounds else "")
        )
    path = _plot(rows, Path(out), burn_in)
    print(f"plot: {path}")
    return {
        "sensor": sensor,
        "stats": rows,
        "nees_result": res_nees,
        "nis_result": res_nis,
        "plot": path,
    }


def _plot(rows: dict[str, sf.ConsistencyStats], out: Path, burn_in: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ref = next(iter(rows.values()))
    k = np.arange(len(ref.nees)) * 0.1
    ax.fill_between(k, ref.nees_lo, ref.nees_hi, color="0.85", label="95% chi-square band")
    for name, s in rows.items():
        ax.plot(k, s.nees, lw=1.2, label=f"{name} ({100 * s.nees_fraction_inside:.0f}% inside)")
    ax.axvline(burn_in * 0.1, color="0.5", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("time since track creation [s]")
    ax.set_ylabel("average NEES over held-out runs")
    ax.set_title("Neighbour filter consistency on UVDAR data")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "tune_filters_nees.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.resolve()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run (used by the tests)")
    ap.add_argument("--out", default="results", help="directory of the plot")
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args(argv)
    if args.seed < 0:
        ap.error(f"--seed: must be >= 0 (a NumPy seed), got {args.seed}")
    try:  # before the tuning: a file at --out had failed after it
        check_out_path("--out", args.out, directory=True)
    except ValueError as exc:
        ap.error(str(exc))
    run(quick=args.quick, out=args.out, seed=args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
