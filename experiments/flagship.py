"""The flagship experiment (``make demo``): the paper's static-goal flight, with and without
communication, over several seeds, against the paper's Table II (and Table I for CVR and
lambda).

Six UAVs fly to a goal 200 m away at v_D = 5 m/s with d_des = 13 m, each running the full
onboard stack (neighbour filters, flocking control, enhanced MRSE fused with VIO over
grass, and without communication the velocity estimator) on simulated UVDAR, IMU and VIO.
Prints a table and writes a top-view trajectory plot and a CVR-over-time plot.

Usage::

    python experiments/flagship.py                 # 4 seeds per mode (as Table II's 4 flights)
    python experiments/flagship.py --seeds 0-7 --out results/flagship
    python experiments/flagship.py --quick         # short flights, 1 seed (for the tests)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import swarmfly.sim as sim
from swarmfly.cli import parse_seeds
from swarmfly.sweep import check_out_path

# The paper's figures (DESIGN.md, "Numbers the paper reports"): Table II (simulation) for
# d_n and sigma_d with and without communication; Table I (real flights, no communication)
# for CVR and lambda, which Table II does not list ("CVR barely changes").
PAPER = {
    True: {"d_n": (13.34, 14.07), "sigma_d": (2.29, 2.48)},
    False: {"d_n": (15.42, 15.91), "sigma_d": (3.58, 4.03)},
    "real": {
        "d_n": (14.28, 15.87),
        "sigma_d": (4.62, 5.48),
        "cvr_mean": (0.87, 0.93),
        "lambda_mean": (0.73, 0.86),
        "lambda_min": (0.37, 0.64),
        "collisions": (0, 0),
    },
}
ROWS = [
    ("d_n", "d_n [m]"),
    ("sigma_d", "sigma_d [m]"),
    ("cvr_mean", "mean CVR"),
    ("lambda_mean", "mean lambda"),
    ("lambda_min", "min lambda"),
    ("collisions", "collisions"),
    ("min_distance", "min distance [m]"),
    ("v_error", "v_e self [m/s]"),
    ("p_error_final", "p_e final [m]"),
    ("trajectory_length", "l_t [m]"),
]


def run_mode(comm: bool, seeds: list[int], quick: bool, progress: bool) -> list[sim.SimLog]:
    """One log per seed (one world each) of paper-static-goal with comm on or off."""
    over: dict[str, object] = {"comm.enabled": comm}
    if quick:
        over["duration"] = 12.0
    cfg = sim.load_config("paper-static-goal", over)
    logs = []
    for s in seeds:
        label = f"{'comm' if comm else 'no comm'} seed {s}"
        logs.append(sim.Simulation(cfg, seed=s).run(progress=progress, desc=label))
    return logs


def _fmt_range(r: tuple[float, float] | None) -> str:
    if r is None:
        return "-"
    return f"{r[0]:.2f}" if r[0] == r[1] else f"{r[0]:.2f}-{r[1]:.2f}"


def table(logs: dict[bool, list[sim.SimLog]]) -> str:
    """The comparison table as text."""
    stats = {}
    for comm, ls in logs.items():
        ms = [lg.metrics() for lg in ls]
        stats[comm] = {k: np.array([float(np.mean(m[k])) for m in ms]) for k, _ in ROWS}
    head = (
        f"{'':18s} | {'sim, comm':>15s} {'paper T.II':>11s} | "
        f"{'sim, no comm':>15s} {'paper T.II':>11s} | {'paper T.I real':>14s}"
    )
    lines = [head, "-" * len(head)]
    for key, label in ROWS:
        cells = []
        for comm in (True, False):
            a = stats[comm][key]
            cells.append(f"{a.mean():8.2f} +-{a.std():5.2f}")
            cells.append(f"{_fmt_range(PAPER[comm].get(key)):>11s}")
        real = _fmt_range(PAPER["real"].get(key))
        lines.append(
            f"{label:18s} | {cells[0]:>15s} {cells[1]} | {cells[2]:>15s} {cells[3]} | {real:>14s}"
        )
    n = {c: len(v) for c, v in logs.items()}
    lines.append(
        f"(mean +- std over {n[True]} / {n[False]} seeds; paper columns: range over its flights;"
        " what moves d_n and sigma_d toward Table II: experiments/table2_sensitivity.py)"
    )
    return "\n".join(lines)


def plots(logs: dict[bool, list[sim.SimLog]], out: Path) -> list[Path]:
    """Top-view trajectories (first seed of each mode) and CVR over time (all seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarmfly import plots as P

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for ax, comm in zip(axes, (True, False)):
        P.top_view(logs[comm][0], ax=ax)
    fig.tight_layout()
    paths.append(out / "flagship_trajectories.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4))
    P.cvr_over_time({"with communication": logs[True], "without": logs[False]}, ax=ax)
    fig.tight_layout()
    paths.append(out / "flagship_cvr.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def main(argv: list[str] | None = None) -> int:
    """Run the experiment; print the table and the plot paths."""
    # the docstring's whole first paragraph, without its RST markup
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("``", ""))
    ap.add_argument("--seeds", default="0-3", help="seeds per mode, e.g. 0-3 (default)")
    ap.add_argument("--out", default="results/flagship", help="directory for plots and logs")
    ap.add_argument("--quick", action="store_true", help="12 s flights, first seed only")
    ap.add_argument("--save-logs", action="store_true", help="also write .npz/.toml logs")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:  # checked before any flight: a bad --seeds or --out fails at once, in one line
        seeds = parse_seeds(args.seeds)
        check_out_path("--out", args.out, directory=True)
    except ValueError as exc:
        ap.error(str(exc))
    if args.quick:
        seeds = seeds[:1]
    out = Path(args.out)
    t0 = time.perf_counter()
    logs = {
        comm: run_mode(comm, seeds, args.quick, progress=not args.no_progress)
        for comm in (True, False)
    }
    wall = time.perf_counter() - t0
    print("paper-static-goal: 6 UAVs, 200 m at v_D = 5 m/s, d_des = 13 m, VIO over grass + MRSE")
    print(table(logs))
    simulated = sum(lg.n_steps * lg.config.dt for ls in logs.values() for lg in ls)
    print(
        f"simulated {simulated:.0f} s of flight in {wall:.1f} s wall ({simulated / wall:.0f}x real time)"
    )
    for p in plots(logs, out):
        print(f"wrote {p}")
    if args.save_logs:
        for comm, ls in logs.items():
            for lg in ls:
                for p in lg.save(
                    out / "logs", f"static-goal-{'comm' if comm else 'nocomm'}-seed{lg.seed}"
                ):
                    print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
