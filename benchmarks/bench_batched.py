"""The batched figure of issue 6 alone: B = 100 worlds x N = 6 UAVs of paper-static-goal.

Steps 100 control periods (past take-off, when the tracks have formed), then times 200 more
and prints UAV-control-periods per CPU-second of the process (the per-core rate) and the
split of the wall time between sensing, the stack and the world. Short enough (a few seconds) to be
run alternately against another build to compare two versions on this noisy host::

    .venv/bin/python benchmarks/bench_batched.py off      # without communication
    .venv/bin/python benchmarks/bench_batched.py on       # with it (radio range 60 m)
    .venv/bin/python benchmarks/bench_batched.py on --repeat 5   # min / median / max of 5

With ``--repeat K`` the timed stretch is stepped K times in a row (K x periods periods; the
flight continues, so each stretch is as far into it as the last) and the rate of each is
reported: on a shared host the spread shows the noise, the maximum the undisturbed rate.

The baseline in the same run: right after each stretch a fixed C++ kernel, the Vasarhelyi
rollout at N = 6 (B = 200 as in section 4 of bench_sim.py, 1500 steps), is timed the same way,
and the loop's rate is also given as a ratio to it: the host's speed of the moment printed beside
each rate, for comparing runs made at different hours (whether the two move exactly alike on a
shared host is itself a measurement: look at the ratio's spread over the stretches).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _rollout import rollout_rate

import swarmfly.sim as sim


def reference_rate() -> float:
    """Agent-steps per CPU-second of the C++ Vasarhelyi rollout at N = 6, B = 200, 1500 steps."""
    return rollout_rate(6, 200, 1500, np.random.default_rng(0))


def main() -> None:
    """Parse the arguments, run the loop and print the rate."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("comm", choices=("on", "off"), help="velocity messages on or off")
    ap.add_argument("--periods", type=int, default=200, help="timed periods (default 200)")
    ap.add_argument("--worlds", type=int, default=100, help="B (default 100)")
    ap.add_argument("--repeat", type=int, default=1, help="timed stretches (default 1)")
    a = ap.parse_args()
    if a.periods < 1 or a.worlds < 1 or a.repeat < 1:
        ap.error("--periods, --worlds and --repeat must be >= 1")
    over = {
        "log.enabled": False,
        "duration": (a.repeat * a.periods + 101) * 0.1,
        "n_worlds": a.worlds,
        "comm.enabled": a.comm == "on",
        "comm.max_range": 60.0,
    }
    cfg = sim.load_config("paper-static-goal", over)
    s = sim.Simulation(cfg, seed=0)
    for _ in range(100):
        s.step()
    n = cfg.n_worlds * cfg.n_agents * a.periods
    rates: list[float] = []
    ratios: list[float] = []
    for _ in range(a.repeat):
        s.timing = dict.fromkeys(s.timing, 0.0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(a.periods):
            s.step()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rates.append(n / cpu)
        ref = reference_rate()
        ratios.append(n / cpu / ref)
        split = " ".join(f"{k} {100 * v / wall:.0f}%" for k, v in s.timing.items())
        print(
            f"comm {a.comm} B={cfg.n_worlds} x N={cfg.n_agents}: {n / cpu / 1e3:.1f} k "
            f"UAV-periods/s per core ({n / wall / 1e3:.1f} k/s wall; {split}); "
            "goal >= 500 k/s per core; "
            f"baseline: Vasarhelyi rollout {ref / 1e6:.1f} M agent-steps/s, "
            f"ratio {1e3 * ratios[-1]:.1f} k UAV-periods per M agent-steps"
        )
    if a.repeat > 1:
        lo, med, hi = np.percentile(rates, [0, 50, 100]) / 1e3
        print(
            f"comm {a.comm}: {a.repeat} stretches, per core min {lo:.1f} / median {med:.1f} / "
            f"max {hi:.1f} k UAV-periods/s; median ratio to the baseline "
            f"{1e3 * float(np.median(ratios)):.1f} k per M"
        )


if __name__ == "__main__":
    main()
