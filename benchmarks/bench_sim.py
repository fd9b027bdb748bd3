"""Speed of the closed-loop simulation (printed figures and ratios, never asserted).

1. Real-time factor of the flagship: one 6-UAV world of paper-static-goal, full onboard stack
   (comm off: the paper's method, with Algorithm 1; comm on: velocities messaged instead).
2. Throughput of B x N batched worlds with the full stack, in UAV-control-periods per second.
3. Cost per UAV-period at N = 6, 60, 600, 6000 in one world at constant density.
4. The Vásárhelyi controller with perfect sensing (the model csviragh/robotsim simulates),
   agent-steps per second at 6, 100 and 400 agents, against robotsim's published
   ~3.0 M, 1.1 M and 0.45 M agent-steps/s on a 2-core machine.

5. Sensing alone per period: the C++ sensor suite (``cpp/src/sensors.cpp``, what the
   simulation runs) against the NumPy reference models of ``swarmfly.sim.sensors`` on the
   same worlds, at 1 x 6 and 100 x 6 (and one world of 600), as a ratio in the same run.

With communication the radio range is 60 m in sections 2-3 (all-pairs messaging would be
N^2 messages per period). Each figure also gives the split of the wall time between sensor
simulation (C++ sensor suite plus building the frame), the stack (C++) and the world
dynamics (C++ kernel). Run::

    .venv/bin/python benchmarks/bench_sim.py            # full
    .venv/bin/python benchmarks/bench_sim.py --quick    # fewer periods
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _rollout import rollout_rate

import swarmfly.sim as sim
from swarmfly.sim.sensors import Comm, Imu, TargetSensor, Uvdar, Vio, uvdar_rows

ROBOTSIM = {6: 3.0e6, 100: 1.1e6, 400: 0.45e6}  # agent-steps/s, 2-core machine


def have_stack() -> bool:
    """Whether the onboard stack is importable."""
    try:
        from swarmfly.stack import OnboardStack  # noqa: F401
    except ImportError:
        return False
    return True


def measure(
    over: dict[str, object], periods: int, warmup: int = 3, validate: bool = False
) -> dict[str, float]:
    """Step a scenario ``periods`` times after ``warmup``; return rates and the time split."""
    base: dict[str, object] = {"log.enabled": False, "duration": (periods + warmup + 1) * 0.1}
    base.update(over)
    cfg = sim.load_config("paper-static-goal", base)
    s = sim.Simulation(cfg, seed=0, validate_frames=validate)
    for _ in range(warmup):
        s.step()
    s.timing = dict.fromkeys(s.timing, 0.0)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(periods):
        s.step()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    uav_periods = cfg.n_worlds * cfg.n_agents * periods
    return {
        "wall": wall,
        "rtf": periods * cfg.dt / wall,
        "rate": uav_periods / wall,
        # CPU seconds of the whole process (all threads): the per-core rate, robust to other
        # jobs on a shared machine
        "rate_cpu": uav_periods / cpu,
        "us_per_uav": wall / uav_periods * 1e6,
        "us_per_uav_cpu": cpu / uav_periods * 1e6,
        **{f"frac_{k}": v / wall for k, v in s.timing.items()},
    }


def split(r: dict[str, float]) -> str:
    """The time split as text."""
    return (
        f"sense {100 * r['frac_sense']:4.0f}% stack {100 * r['frac_stack']:4.0f}% "
        f"world {100 * r['frac_world']:4.0f}%"
    )


class NumpySensing:
    """The NumPy reference models driven as the simulation drove them before the C++ suite."""

    def __init__(self, s: sim.Simulation) -> None:
        cfg = s.config
        B, N = cfg.n_worlds, cfg.n_agents
        rngs = [np.random.default_rng(k) for k in range(6)]
        self.s = s
        self.uvdar = Uvdar(cfg.uvdar, rngs[0])
        self.phase = rngs[1].uniform(0.0, 1.0 / cfg.uvdar.rate_hz, (B, N))
        self.imu = Imu(cfg.imu, B, N, rngs[2])
        self.vio = Vio(cfg.vio, B, N, rngs[3])
        self.comm = Comm(cfg.comm, B, N, rngs[4])
        self.target = TargetSensor(cfg.target_sensor, rngs[5])
        self.no_target = self.target.measure(np.full((B, N, 2), np.nan))

    def sense(self) -> dict[str, object]:
        """One period's sensor data, as a dict of the frame's fields."""
        w, cfg = self.s.world, self.s.config
        t, dt = w.t, cfg.dt
        obs = uvdar_rows(
            self.uvdar,
            self.phase,
            w.p_prev,
            w.p,
            w.heading_prev,
            w.heading,
            t - dt,
            t,
            cfg.dynamics.v_max,
        )
        vio = self.vio.step(w.p - w.p_prev, w.v, w.acc_mean, dt)
        msg = self.comm.step(t - dt, t, w.p, np.zeros_like(w.p))
        tz, tR, tseen = (
            self.target.measure(w.target_p[:, None, :] - w.p) if w.is_target else self.no_target
        )
        return {
            **obs,
            "imu_acc": self.imu.measure(w.acc_mean, dt),
            "vio_p": vio.p,
            "comm_v": msg.v,
            "goal_L": w.goal_local(),
            "target_z": tz,
            "target_R": tR,
            "target_seen": tseen,
        }


def sensing(B: int, N: int, periods: int, comm: bool) -> tuple[float, float, float]:
    """Seconds per period of the C++ suite's sense() and of the NumPy reference, and rows."""
    over = {"n_worlds": B, "n_agents": N, "comm.enabled": comm, "comm.max_range": 60.0}
    cfg = sim.load_config("paper-static-goal", {"log.enabled": False, **over})
    s = sim.Simulation(cfg, seed=0, stack=None, validate_frames=False)
    ref = NumpySensing(s)
    v_cmd = np.tile([3.0, 0.0], (B, N, 1))
    t_cpp = t_np = 0.0
    rows = 0
    for k in range(periods + 3):
        s.world.step(v_cmd, np.zeros((B, N)), cfg.dt)
        t0 = time.perf_counter()
        f = s.sense()
        t1 = time.perf_counter()
        ref.sense()
        t2 = time.perf_counter()
        if k >= 3:
            t_cpp += t1 - t0
            t_np += t2 - t1
            rows += f.obs_world.shape[0]
    return t_cpp / periods, t_np / periods, rows / periods


def main() -> None:
    """Run and print all figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    q = 0.25 if args.quick else 1.0
    stack = have_stack()
    mode = {} if stack else {"mode": "perfect"}
    if not stack:
        print("swarmfly.stack is not importable: sections 1-3 use perfect sensing instead")

    print("\n1. flagship real-time factor (1 world x 6 UAVs, full stack, UVDAR/IMU/VIO simulated)")
    for comm in (False, True):
        r = measure({**mode, "comm.enabled": comm}, int(550 * q))
        rv = measure({**mode, "comm.enabled": comm}, int(550 * q), validate=True)
        print(
            f"   comm {'on ' if comm else 'off'}: {r['rtf']:8.0f}x real time "
            f"({r['us_per_uav']:.1f} us per UAV-period; {split(r)}); goal >= 200x; "
            f"{rv['rtf']:.0f}x with SensorFrame validation"
        )

    print(
        "\n2. batched throughput, full stack, 10 s into the flight (UAV-control-periods per "
        "second; per core = per CPU-second of the process)"
    )
    for comm in (False, True):
        for B, N, threads in ((100, 6, 1), (100, 6, 2), (10, 60, 1), (1, 600, 1)):
            r = measure(
                {
                    **mode,
                    "n_worlds": B,
                    "n_agents": N,
                    "threads": threads,
                    "comm.enabled": comm,
                    "comm.max_range": 60.0,
                },
                max(3, int(60 * q)),  # 60 periods: 36 k UAV-periods at 100 x 6
                warmup=100,  # in flight: the first seconds (hover, take-off) are cheaper
            )
            print(
                f"   comm {'on ' if comm else 'off'} B={B:4d} x N={N:5d}, {threads} thread(s): "
                f"{r['rate'] / 1e3:8.1f} k/s wall, {r['rate_cpu'] / 1e3:8.1f} k/s per core "
                f"({split(r)}); goal >= 500 k/s per core"
            )

    print("\n3. cost per UAV-period at constant density (one world, 13 m lattice, 2 s in)")
    for comm in (False, True):
        costs = {}
        for N, periods in ((6, 200), (60, 60), (600, 10), (6000, 3)):
            over = {**mode, "n_agents": N, "comm.enabled": comm, "comm.max_range": 60.0}
            # 20 periods in: every UAV tracks its neighbours (the first periods are cheaper)
            r = measure(over, max(2, int(periods * q)), warmup=20)
            costs[N] = r["us_per_uav_cpu"]
            print(
                f"   comm {'on ' if comm else 'off'} N={N:5d}: {r['us_per_uav_cpu']:9.2f} us CPU "
                f"per UAV-period ({split(r)})"
            )
        print(
            f"   comm {'on ' if comm else 'off'} ratio N=6000 / N=60: "
            f"{costs[6000] / costs[60]:.2f} "
            # --quick times N = 6000 over 2 periods: one host hiccup flips the ratio
            f"({'quick: too few periods to judge; ' if args.quick else ''}goal <= 2); "
            f"N=60 / N=6: {costs[60] / costs[6]:.2f}"
        )

    print("\n4. Vasarhelyi controller, perfect sensing (robotsim's model), agent-steps per second")
    for N, periods in ((6, 400), (100, 100), (400, 40)):
        B = max(1, 600 // N) if N < 100 else 1
        r = measure(
            {"mode": "perfect", "controller": "vasarhelyi", "n_agents": N, "n_worlds": B},
            max(5, int(periods * q)),
        )
        single = measure(
            {"mode": "perfect", "controller": "vasarhelyi", "n_agents": N},
            max(5, int(periods * q)),
        )
        print(
            f"   N={N:4d}: batched (B={B:3d}) {r['rate'] / 1e6:6.3f} M/s, one world "
            f"{single['rate'] / 1e6:6.3f} M/s; robotsim {ROBOTSIM[N] / 1e6:.2f} M/s -> "
            f"ratio {r['rate'] / ROBOTSIM[N]:.2f} batched, {single['rate'] / ROBOTSIM[N]:.2f} single"
        )
    r = measure(
        {"mode": "perfect", "controller": "flocking", "n_agents": 6, "n_worlds": 100}, int(100 * q)
    )
    print(f"   (paper's flocking law, perfect sensing, B=100 x N=6: {r['rate'] / 1e6:.3f} M/s)")
    print("   the same model and loop entirely in C++ (VasarhelyiController.rollout, CPU time):")
    rng = np.random.default_rng(0)
    for N in (6, 100, 400):
        B = max(1, 1200 // N)
        rate = rollout_rate(N, B, max(20, int(300 * q)), rng)
        print(
            f"   N={N:4d}: C++ rollout (B={B:3d}) {rate / 1e6:6.2f} M/s; robotsim "
            f"{ROBOTSIM[N] / 1e6:.2f} M/s -> ratio {rate / ROBOTSIM[N]:.1f}"
        )

    print("\n5. sensing alone per period: C++ sensor suite vs the NumPy reference models")
    for B, N, periods in ((1, 6, 400), (100, 6, 40), (1, 600, 20)):
        for comm in (False, True):
            c, n, rows = sensing(B, N, max(5, int(periods * q)), comm)
            print(
                f"   B={B:3d} x N={N:4d} comm {'on ' if comm else 'off'}: C++ {c * 1e6:8.1f} us "
                f"({c * 1e6 / (B * N):6.3f} us per UAV), NumPy {n * 1e6:8.1f} us "
                f"({n * 1e6 / (B * N):6.3f} us per UAV) -> NumPy / C++ = {n / c:5.1f}; "
                f"{rows:.0f} UVDAR rows"
            )


if __name__ == "__main__":
    main()
