"""Neighbour filter bank speed: swarmfly.replay vs FilterPy vs the NumPy reference.

Runs the same measurement stream (one track, alternating position and velocity
measurements, variable dt) through each and prints microseconds per measurement and
the ratios; also runs the C++ Google Benchmark binary when it has been built
(`make test-cpp` builds it). Usage: python benchmarks/bench_filters.py [--n 20000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np

import swarmfly
from swarmfly.reference.filters import A_matrix, replay_reference

ROOT = Path(__file__).resolve().parents[1]


def stream(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.02, 0.08, n))
    kind = (np.arange(n) % 3 == 1).astype(np.int8)
    kind[0] = 0
    z = rng.normal(0, 1, (n, 2))
    R = np.tile(np.eye(2) * 0.25, (n, 1, 1))
    return dict(t=t, uav_id=np.zeros(n, np.int64), kind=kind, z=z, R=R)


def best_of(fn, repeat: int) -> float:
    """Best CPU time of ``repeat`` runs (process time: robust on a shared machine, and what
    Google Benchmark's cpu_time reports for the C++ rows)."""
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def run_filterpy(params: swarmfly.NeighbourFilterParams, log) -> None:
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=6, dim_z=2)
    kf.x = np.r_[log["z"][0], 0, 0, 0, 0].reshape(6, 1)
    kf.P = np.diag(params.initial_covariance)
    Hp = np.zeros((2, 6))
    Hp[0, 0] = Hp[1, 1] = 1
    Hv = np.zeros((2, 6))
    Hv[0, 2] = Hv[1, 3] = 1
    q = np.diag(params.process_noise)
    t_prev = log["t"][0]
    for i in range(1, len(log["t"])):
        dt = log["t"][i] - t_prev
        t_prev = log["t"][i]
        kf.predict(F=A_matrix(dt), Q=q * dt)
        kf.update(log["z"][i].reshape(2, 1), R=log["R"][i], H=Hp if log["kind"][i] == 0 else Hv)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="measurements in the stream")
    args = ap.parse_args()
    params = swarmfly.NeighbourFilterParams(gate_probability=None, timeout=1e9)
    log = stream(args.n)
    n_small = min(args.n, 4000)
    small = {k: v[:n_small] for k, v in log.items()}

    t_replay = best_of(lambda: swarmfly.replay(params, log), 5) / args.n
    t_fpy = best_of(lambda: run_filterpy(params, small), 2) / n_small
    t_ref = best_of(lambda: replay_reference(params, **small), 2) / n_small
    t_nocov = best_of(lambda: swarmfly.replay(params, log, store_covariance=False), 5) / args.n
    rows = [
        ("swarmfly.replay", t_replay),
        ("swarmfly.replay (no covariance)", t_nocov),
        ("FilterPy KalmanFilter", t_fpy),
        ("NumPy reference", t_ref),
    ]

    cpp = ROOT / "build" / "cpp" / "bench_filters"
    if cpp.exists():
        out = subprocess.run(
            [str(cpp), "--benchmark_format=json", "--benchmark_min_time=0.2"],
            capture_output=True,
            text=True,
            check=True,
        )
        for b in json.loads(out.stdout)["benchmarks"]:
            rows.insert(0, (f"C++ {b['name']}", b["cpu_time"] * 1e-9))

    print(f"{'implementation (CPU time)':34s} {'us/measurement':>15s} {'FilterPy / this':>16s}")
    for name, sec in rows:
        print(f"{name:34s} {sec * 1e6:15.3f} {t_fpy / sec:16.1f}")


if __name__ == "__main__":
    main()
