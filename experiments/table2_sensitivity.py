"""What moves the flagship toward the paper's Table II: the preset's d_n and sigma_d with and
without communication as one simulated effect at a time is varied, and a combination of them.

The flagship (``make demo``) keeps the paper's direction (sigma_d larger without
communication, no collisions) but its swarm is tighter and more regular than the paper's
simulated one: d_n 12.3-12.6 m against 13.3-15.9 m, sigma_d 1.3-1.6 m against 2.3-4.0 m.
This sweeps, from ``paper-static-goal``, the velocity disturbance (``dynamics.gust_sigma``),
the UVDAR range bias and noise (``uvdar.radial_bias_rel``, ``uvdar.radial_rel_3``), the
spread of the UAVs' response times (``dynamics.tau_spread``, which Algorithm 1's one model
does not know) and that model's own time constant (``stack.velocity.q1``), each alone, then flies combinations; it prints d_n, sigma_d and the closest
approach beside Table II and writes a CSV of every run and a figure. docs/model/sim.md
("Toward Table II") has the measured figures and what they say.

Usage::

    python experiments/table2_sensitivity.py                   # 4 seeds x 8 worlds per point
    python experiments/table2_sensitivity.py --seeds 0-7 --backend dask --out DIR
    python experiments/table2_sensitivity.py --quick           # 12 s flights, 2 worlds
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import swarmfly.sim as sim
from swarmfly.cli import parse_seeds
from swarmfly.sweep import BACKENDS, MAX_WORKERS, check_out_path, run_sweep

PRESET = "paper-static-goal"
# The paper's Table II (simulation, 4 flights per mode): the range of its flights.
PAPER = {True: {"d_n": (13.34, 14.07), "sigma_d": (2.29, 2.48)},
         False: {"d_n": (15.42, 15.91), "sigma_d": (3.58, 4.03)}}  # fmt: skip
# One effect at a time: (key, what it is, values); the preset's own value among them.
KNOBS: list[tuple[str, str, list[float]]] = [
    ("dynamics.gust_sigma", "velocity disturbance sigma [m/s]", [0.0, 0.3, 0.6, 1.0]),
    ("uvdar.radial_bias_rel", "UVDAR range bias (relative)", [-0.1, -0.05, 0.0, 0.05]),
    ("uvdar.radial_rel_3", "UVDAR radial sigma, 3 markers (rel.)", [0.05, 0.1, 0.2]),
    ("dynamics.tau_spread", "spread of the UAVs' tau (log sigma)", [0.0, 0.15, 0.4]),
    ("stack.velocity.q1", "Algorithm 1's eq:ve q1 (q2 = 1 - q1)", [0.6, 0.8187, 0.9, 0.95]),
]
# Keys set with another: eq:ve's q2 keeps its DC gain q2 / (1 - q1) at 1 (the preset's
# q1 = exp(-dt / tau) with tau = 0.5 s, the UAVs' own; 0.6 / 0.9 / 0.95 model tau = 0.2 /
# 0.95 / 1.95 s).
COUPLED: dict[str, Callable[[float], dict[str, Any]]] = {
    "stack.velocity.q1": lambda q1: {"stack.velocity.q2": round(1.0 - q1, 12)},
}
# Combinations: a stronger disturbance and a range under-estimate together, then the same
# with Algorithm 1 claiming an uncertainty as large as the disturbance.
COMBOS: list[tuple[str, dict[str, Any]]] = [
    ("the preset", {}),
    ("gusts 1.0 m/s, range -5 %", {"dynamics.gust_sigma": 1.0, "uvdar.radial_bias_rel": -0.05}),
    (
        "the same, model_sigma 1.0",
        {
            "dynamics.gust_sigma": 1.0,
            "uvdar.radial_bias_rel": -0.05,
            "stack.velocity.model_sigma": 1.0,
        },
    ),
]
METRICS = ("d_n", "sigma_d", "min_distance", "collisions", "cvr_mean")


def preset_value(key: str) -> Any:
    """The preset's value of a dotted key (the configuration with every default filled in)."""
    node: Any = sim.load_config(PRESET).to_dict()
    for part in key.split("."):
        node = node[part]
    return node


def sweep_point(
    overrides: dict[str, Any], grid: dict[str, list[Any]], seeds: list[int], args: Any
) -> Any:
    """Every run of the grid (and comm on / off) from the preset with ``overrides``."""
    base = {"n_worlds": args.worlds, **overrides}
    if args.quick:
        base["duration"] = 12.0
    cfg = sim.load_config(PRESET, base)
    return run_sweep(
        cfg,
        {**grid, "comm.enabled": [True, False]},
        seeds,
        backend=args.backend,
        workers=args.workers,
        progress=not args.no_progress,
    )


def summary(runs: Any, by: list[str]) -> Any:
    """Mean and std over the runs (every seed and world) of d_n and sigma_d, the closest
    approach over them, the collisions summed, per ``by`` group."""
    g = runs.groupby(by, sort=False)
    out = g[["d_n", "sigma_d", "cvr_mean"]].mean()
    out["d_n_std"] = g["d_n"].std(ddof=0)
    out["sigma_d_std"] = g["sigma_d"].std(ddof=0)
    out["min_distance"] = g["min_distance"].min()
    out["collisions"] = g["collisions"].sum()
    out["runs"] = g.size()
    return out


def _cell(row: Any) -> str:
    return (
        f"{row.d_n:6.2f} +-{row.d_n_std:5.2f} {row.sigma_d:5.2f} +-{row.sigma_d_std:5.2f} "
        f"{row.min_distance:6.2f} {int(row.collisions):4d}"
    )


def table(knob_rows: dict[str, Any], combo_rows: Any) -> str:
    """The text table: one line per knob value and per combination, comm | no comm."""
    head = f"{'':44s} | {'comm':^36s} | {'no comm':^36s}"
    sub = f"{'':44s} |" + f" {'d_n [m]':>14s} {'sigma_d [m]':>13s} {'min d':>6s} {'coll':>4s} |" * 2
    paper = f"{'paper Table II (range over 4 flights)':44s} |" + "".join(
        f" {PAPER[c]['d_n'][0]:6.2f}-{PAPER[c]['d_n'][1]:5.2f}   "
        f"{PAPER[c]['sigma_d'][0]:5.2f}-{PAPER[c]['sigma_d'][1]:4.2f}    {'-':>6s} {'-':>4s} |"
        for c in (True, False)
    )
    lines = [head, sub, "-" * len(sub), paper]
    for key, label, _ in KNOBS:
        s = knob_rows[key]
        lines.append(f"{label} ({key})")
        mark = preset_value(key)
        for v in s.index.get_level_values(0).unique():
            star = "*" if v == mark else " "
            cells = [_cell(s.loc[(v, c)]) for c in (True, False)]
            lines.append(f"  {v:>8g}{star:34s} | {cells[0]} | {cells[1]}")
    lines.append("combinations")
    for name in combo_rows.index.get_level_values(0).unique():
        cells = [_cell(combo_rows.loc[(name, c)]) for c in (True, False)]
        lines.append(f"  {name:42s} | {cells[0]} | {cells[1]}")
    n = int(combo_rows["runs"].iloc[0])
    lines.append(
        f"(mean +- std over {n} runs per point (seeds x worlds); min d: closest approach of any "
        "run [m]; coll: collisions summed; * the preset's value)"
    )
    return "\n".join(lines)


def plot(knob_rows: dict[str, Any], path: Path) -> None:
    """d_n, sigma_d and the closest approach against each knob, with Table II's bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {True: "tab:blue", False: "tab:orange"}
    names = {True: "with communication", False: "without"}
    fig, axes = plt.subplots(3, len(KNOBS), figsize=(3.4 * len(KNOBS), 8), sharey="row")
    for col, (key, label, _) in enumerate(KNOBS):
        s = knob_rows[key]
        values = np.array(s.index.get_level_values(0).unique(), dtype=float)
        for comm in (True, False):
            r = s.xs(comm, level=1).loc[values]
            for row, (metric, err) in enumerate([("d_n", "d_n_std"), ("sigma_d", "sigma_d_std")]):
                ax = axes[row, col]
                ax.errorbar(values, r[metric], yerr=r[err], color=colors[comm], marker="o",
                            capsize=3, label=names[comm])  # fmt: skip
                lo, hi = PAPER[comm][metric]
                ax.axhspan(lo, hi, color=colors[comm], alpha=0.15, lw=0)
            axes[2, col].plot(values, r["min_distance"], color=colors[comm], marker="o")
        for ax in axes[:, col]:
            ax.axvline(float(preset_value(key)), color="grey", ls=":", lw=1)
            ax.set_xticks(values, [f"{v:g}" for v in values], fontsize=8)
            ax.grid(alpha=0.3)
        axes[2, col].axhline(1.0, color="red", lw=1, ls="--")
        axes[2, col].set_xlabel(f"{label}\n{key}", fontsize=8)
    axes[0, 0].set_ylabel("d_n [m]")
    axes[1, 0].set_ylabel("sigma_d [m]")
    axes[2, 0].set_ylabel("closest approach [m]")
    axes[0, 0].legend(fontsize=8, loc="upper left")
    fig.suptitle(
        f"{PRESET}: one effect at a time (shaded: the paper's Table II; dotted: the preset; "
        "dashed: collision distance)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the sweeps; print the table, write the CSV and the figure."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("``", ""))
    ap.add_argument("--seeds", default="0-3", help="seeds per point, e.g. 0-3 (default)")
    ap.add_argument("--worlds", type=int, default=8, help="worlds per run (default 8)")
    ap.add_argument("--backend", choices=BACKENDS, default="processes")
    ap.add_argument("--workers", type=int, default=None, help="pool size (default: CPUs)")
    ap.add_argument("--out", default="results/table2", help="directory for the CSV and figure")
    ap.add_argument("--quick", action="store_true", help="12 s flights, 2 worlds, first seed")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:  # checked before any flight
        seeds = parse_seeds(args.seeds)
        check_out_path("--out", args.out, directory=True)
        if not 1 <= args.worlds <= 1000:
            raise ValueError(f"--worlds: must be in [1, 1000], got {args.worlds}")
        if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
            raise ValueError(f"--workers: must be in [1, {MAX_WORKERS}], got {args.workers}")
    except ValueError as exc:
        ap.error(str(exc))
    if args.quick:
        seeds, args.worlds = seeds[:1], 2
    import pandas as pd

    t0 = time.perf_counter()
    knob_rows, runs = {}, []
    for key, _, values in KNOBS:
        if key in COUPLED:  # one sweep per value, its partner set with it
            parts = [
                sweep_point({key: v, **COUPLED[key](v)}, {}, seeds, args).assign(**{key: v})
                for v in values
            ]
            r = pd.concat(parts, ignore_index=True)
        else:
            r = sweep_point({}, {key: values}, seeds, args)
        knob_rows[key] = summary(r, [key, "comm.enabled"])
        runs.append(r.assign(study=key))
    combos = []
    for name, over in COMBOS:
        r = sweep_point(over, {}, seeds, args).assign(combination=name)
        combos.append(r)
        runs.append(r.assign(study="combination", **over))
    combo_rows = summary(pd.concat(combos), ["combination", "comm.enabled"])
    wall = time.perf_counter() - t0
    print(table(knob_rows, combo_rows))
    n_runs = sum(len(r) for r in runs)
    print(f"{n_runs} flights of {PRESET} in {wall:.1f} s wall")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv = out / "table2_sensitivity.csv"
    pd.concat(runs, ignore_index=True).to_csv(csv, index=False)
    print(f"wrote {csv}")
    fig = out / "table2_sensitivity.png"
    plot(knob_rows, fig)
    print(f"wrote {fig}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
