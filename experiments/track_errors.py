"""How accurate and how consistent the neighbour tracks are over a flight, with and without
communication: the RMS error per axis of the tracks' relative positions and velocities and
their mean NEES (2 for a consistent filter), by time window.

The tracks are the bank's, as the controller reads them (``SimLog.track_errors``): without
communication their velocities come from Algorithm 1 (eq:ve), with it from the messages.
The first windows show the start of a flight from rest, where Algorithm 1 starts every
estimate from the bank's own velocity; docs/model/velocity.md ("Accuracy of the tracks")
quotes this table. It writes the table as a CSV and a figure of the velocity error over the
flight.

Usage::

    python experiments/track_errors.py                 # paper-static-goal, seeds 0-3
    python experiments/track_errors.py --seeds 0-7 --worlds 2 --out DIR
    python experiments/track_errors.py --quick         # 8 s flights, first seed
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import swarmfly.sim as sim
from swarmfly.cli import parse_seeds
from swarmfly.sweep import check_out_path

# Time windows (start, end] [s]: the take-off from rest, its settling, the steady flight.
WINDOWS: tuple[tuple[float, float], ...] = ((0.0, 1.0), (1.0, 2.0), (2.0, 5.0), (5.0, np.inf))


def window_table(
    te: dict[str, np.ndarray], windows: tuple[tuple[float, float], ...] = WINDOWS
) -> list[dict[str, Any]]:
    """One row per window of :meth:`SimLog.track_errors` output: the RMS per axis of the
    position and velocity errors, the mean position and velocity NEES (NaN for a window
    without rows), the row count."""
    rows = []
    for lo, hi in windows:
        m = (te["t"] > lo) & (te["t"] <= hi)
        n = int(m.sum())

        def mean(x: np.ndarray, m: np.ndarray = m, n: int = n) -> float:
            return float(np.mean(x[m])) if n else np.nan

        rows.append(
            {
                "window": f"({lo:g}, {'end' if np.isinf(hi) else f'{hi:g}'}] s",
                "n": n,
                "p_rms": np.sqrt(mean(te["p_error"] ** 2)),
                "v_rms": np.sqrt(mean(te["v_error"] ** 2)),
                "p_nees": mean(te["p_nees"]),
                "v_nees": mean(te["v_nees"]),
            }
        )
    return rows


def flight_errors(
    preset: str,
    comm: bool,
    seeds: list[int],
    worlds: int,
    duration: float | None = None,
    progress: bool = False,
) -> dict[str, np.ndarray]:
    """:meth:`SimLog.track_errors` of every seed's flight, the rows joined, with a ``seed``
    column (``world`` counts within a seed's flight)."""
    over: dict[str, Any] = {
        "comm.enabled": comm,
        "n_worlds": worlds,
        "log.tracks": True,
        "log.tracks_every": 1,
    }
    if duration is not None:
        over["duration"] = duration
    parts = []
    for seed in seeds:
        cfg = sim.load_config(preset, over)
        label = f"{'comm' if comm else 'no comm'} seed {seed}"
        te = sim.Simulation(cfg, seed=seed).run(progress=progress, desc=label).track_errors()
        te["seed"] = np.full(te["t"].shape, seed)
        parts.append(te)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def plot(errors: dict[bool, dict[str, np.ndarray]], path: Path, bin_s: float = 0.5) -> Path:
    """The tracks' velocity error (RMS per axis) over the flight, in bins of ``bin_s``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for comm, te in errors.items():
        b = np.floor(te["t"] / bin_s).astype(int)
        sq = np.bincount(b, weights=np.mean(te["v_error"] ** 2, axis=1))
        cnt = np.bincount(b)
        ok = cnt > 0
        t = (np.arange(len(cnt)) + 0.5) * bin_s
        label = "with communication" if comm else "without (Algorithm 1)"
        ax.plot(t[ok], np.sqrt(sq[ok] / cnt[ok]), label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("track velocity error, RMS per axis [m/s]")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """Fly the preset with and without communication; print the table, write CSV and plot."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("``", ""))
    ap.add_argument("--preset", default="paper-static-goal", help="scenario (default flagship)")
    ap.add_argument("--seeds", default="0-3", help="seeds, e.g. 0-3 (default)")
    ap.add_argument("--worlds", type=int, default=1, help="worlds per seed (default 1)")
    ap.add_argument("--out", default="results/track_errors", help="directory for CSV and plot")
    ap.add_argument("--quick", action="store_true", help="8 s flights, first seed only")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:  # checked before any flight
        seeds = parse_seeds(args.seeds)
        if not 1 <= args.worlds <= 1000:
            raise ValueError(f"--worlds: must be in [1, 1000], got {args.worlds}")
        check_out_path("--out", args.out, directory=True)
        sim.load_config(args.preset)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        ap.error(f"--preset: {msg}" if not isinstance(exc, ValueError) else msg)
    duration = 8.0 if args.quick else None
    if args.quick:
        seeds = seeds[:1]
    import pandas as pd

    t0 = time.perf_counter()
    errors = {
        comm: flight_errors(
            args.preset, comm, seeds, args.worlds, duration, progress=not args.no_progress
        )
        for comm in (True, False)
    }
    df = pd.concat(
        [pd.DataFrame(window_table(te)).assign(comm=comm) for comm, te in errors.items()],
        ignore_index=True,
    )
    which = f"seed {seeds[0]}, 8 s flights (--quick)" if args.quick else f"seeds {args.seeds}"
    print(f"{args.preset}: neighbour tracks, {which} x {args.worlds} world(s)")
    print("(RMS per axis of the relative errors; NEES 2 when consistent)")
    print(df.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    out = Path(args.out)
    df.to_csv(out / "track_errors.csv", index=False)
    print(f"wrote {out / 'track_errors.csv'}")
    print(f"wrote {plot(errors, out / 'track_errors.png')}")
    print(f"[{time.perf_counter() - t0:.1f} s]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
