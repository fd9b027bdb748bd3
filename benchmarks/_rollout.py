"""The one timing of the C++ Vasarhelyi rollout (bench_sim.py section 4, bench_batched.py's
baseline): agents on a 13 m lattice with 1 m of noise, flying towards a far goal."""

from __future__ import annotations

import time

import numpy as np

import swarmfly


def rollout_rate(n_agents: int, n_worlds: int, steps: int, rng: np.random.Generator) -> float:
    """Agent-steps per CPU-second of ``VasarhelyiController.rollout`` on B x N agents."""
    side = int(np.ceil(np.sqrt(n_agents)))
    xy = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n_agents]
    p0 = np.tile(xy * 13.0, (n_worlds, 1, 1)) + rng.normal(0, 1, (n_worlds, n_agents, 2))
    ctrl = swarmfly.VasarhelyiController()
    goal = np.tile([1e5, 0.0], (n_worlds, 1))
    t0 = time.process_time()
    ctrl.rollout(p0, np.zeros_like(p0), goal, steps, record_every=steps)
    return n_worlds * n_agents * steps / (time.process_time() - t0)
