"""How accurate and how consistent the neighbour tracks are over a flight, with and without
communication: the RMS error per axis of the tracks' relative positions and velocities and
their mean NEES (2 for a consistent filter), by time window.

The tracks are the bank's, as the controller reads them (``SimLog.track_errors``): without
communication their velocities come from Algorithm 1 (eq:ve), with it from the messages.
The first windows show the start of a flight from rest, where Algorithm 1 (re)starts every
estimate from the bank's own velocity; docs/model/velocity.md quotes this table.

Usage::

    python experiments/track_errors.py                 # paper-static-goal, seeds 0-3
    python experiments/track_errors.py --seeds 0-7 --worlds 2 --out tracks.csv
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

import swarmfly.sim as sim
from swarmfly.cli import parse_seeds
from swarmfly.sweep import check_out_path

# Time windows (start, end] [s]: the take-off from rest, its settling, the steady flight.
WINDOWS = ((0.0, 1.0), (1.0, 2.0), (2.0, 5.0), (5.0, np.inf))


def window_table(te: dict[str, np.ndarray], windows=WINDOWS) -> list[dict[str, Any]]:
    """One row per window of :meth:`SimLog.track_errors` output: the RMS per axis of the
    position and velocity errors, the mean position and velocity NEES, the row count."""
    rows = []
    for lo, hi in windows:
        m = (te["t"] > lo) & (te["t"] <= hi)
        rows.append(
            {
                "window": f"({lo:g}, {hi:g}] s",
                "n": int(m.sum()),
                "p_rms": float(np.sqrt(np.mean(te["p_error"][m] ** 2))),
                "v_rms": float(np.sqrt(np.mean(te["v_error"][m] ** 2))),
                "p_nees": float(np.mean(te["p_nees"][m])),
                "v_nees": float(np.mean(te["v_nees"][m])),
            }
        )
    return rows


def flight_errors(preset: str, comm: bool, seeds: list[int], worlds: int) -> dict[str, Any]:
    """:meth:`SimLog.track_errors` of every seed's flight, the rows joined."""
    parts = []
    for seed in seeds:
        cfg = sim.load_config(
            preset,
            {"comm.enabled": comm, "n_worlds": worlds, "log.tracks": True, "log.tracks_every": 1},
        )
        parts.append(sim.Simulation(cfg, seed=seed).run().track_errors())
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def main(argv: list[str] | None = None) -> int:
    """Fly the preset with and without communication; print the table, write the CSV."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper-static-goal", help="scenario (default flagship)")
    ap.add_argument("--seeds", default="0-3", help="seeds, e.g. 0-3 (default)")
    ap.add_argument("--worlds", type=int, default=1, help="worlds per seed (default 1)")
    ap.add_argument("--out", default=None, help="CSV of the table (default: none)")
    args = ap.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
        if not 1 <= args.worlds <= 1000:
            raise ValueError(f"--worlds: must be in [1, 1000], got {args.worlds}")
        if args.out is not None:
            check_out_path("--out", args.out, directory=False)
        sim.load_config(args.preset)
    except (ValueError, FileNotFoundError) as exc:
        ap.error(str(exc))
    import pandas as pd

    tables = []
    for comm in (True, False):
        te = flight_errors(args.preset, comm, seeds, args.worlds)
        tables.append(pd.DataFrame(window_table(te)).assign(comm=comm))
    df = pd.concat(tables, ignore_index=True)
    print(f"{args.preset}: neighbour tracks, seeds {args.seeds} x {args.worlds} world(s)")
    print("(RMS per axis of the relative errors; NEES 2 when consistent)")
    print(df.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    if args.out is not None:
        df.to_csv(args.out, index=False)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
