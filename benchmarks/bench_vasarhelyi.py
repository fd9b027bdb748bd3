"""The Vásárhelyi baseline with perfect sensing, closed loop entirely in C++, against the
figures of csviragh/robotsim (the reference simulator of that model) on a 2-core machine.

Agents start on a 13 m lattice (constant density in N); B worlds of N agents, 300
control periods. Prints agent-steps per second (CPU time) and the ratio to robotsim.
Usage: python benchmarks/bench_vasarhelyi.py [--steps 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import swarmfly

ROBOTSIM = {6: 3.0e6, 100: 1.1e6, 400: 0.45e6}  # agent-steps/s, from the issue


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    ctrl = swarmfly.VasarhelyiController()
    rng = np.random.default_rng(0)
    print(f"{'N':>5s} {'B':>5s} {'M agent-steps/s':>16s} {'robotsim':>9s} {'ratio':>6s}")
    for n in (6, 100, 400, 6000):
        b = max(1, 1200 // n)
        side = int(np.ceil(np.sqrt(n)))
        xy = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 13.0
        p0 = np.tile(xy, (b, 1, 1)) + rng.normal(0, 1, (b, n, 2))
        goal = np.tile([1e5, 0.0], (b, 1))
        steps = args.steps if n < 6000 else max(10, args.steps // 10)
        t0 = time.process_time()
        ctrl.rollout(p0, np.zeros_like(p0), goal, steps, record_every=steps)
        rate = b * n * steps / (time.process_time() - t0)
        ref = ROBOTSIM.get(n)
        ratio = f"{rate / ref:6.1f}" if ref else "     -"
        print(f"{n:5d} {b:5d} {rate / 1e6:16.2f} {(ref or 0) / 1e6:9.2f} {ratio}")


if __name__ == "__main__":
    main()
