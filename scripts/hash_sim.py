"""Bit-identity check of the closed loop: one sha256 per scenario of every stack output and
world state over 220 control periods.

Equal hashes before and after a change mean the change left every flight bit for bit the
same (on this machine and build: glibc's FMA variants of exp, sin, atan2, ... give other
hashes than its plain ones, docs/model/sim.md). Run it on both builds and compare::

    .venv/bin/python scripts/hash_sim.py

Scenarios: ``paper-static-goal`` without and with communication (radio range 60 m) and
``paper-interception``, 20 worlds each, seed 3, logging off.
"""

from __future__ import annotations

import argparse
import hashlib
from typing import Any

import numpy as np

import swarmfly.sim as sim

SCENARIOS: list[tuple[str, str, dict[str, Any]]] = [
    ("static comm off", "paper-static-goal", {"comm.enabled": False}),
    ("static comm on ", "paper-static-goal", {"comm.enabled": True, "comm.max_range": 60.0}),
    ("interception   ", "paper-interception", {}),
]


def main() -> None:
    """Print one hash prefix per scenario."""
    argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0]).parse_args()
    for label, preset, over in SCENARIOS:
        cfg = sim.load_config(
            preset, {"log.enabled": False, "duration": 25.0, "n_worlds": 20, **over}
        )
        s = sim.Simulation(cfg, seed=3)
        h = hashlib.sha256()
        for _ in range(220):
            _, out = s.step()
            for a in (
                out.v_cmd,
                out.heading_cmd,
                out.p_est,
                out.v_est,
                out.lam,
                out.n_neighbours,
                s.world.p,
                s.world.v,
            ):
                h.update(np.ascontiguousarray(a).tobytes())
        print(label, h.hexdigest()[:16])


if __name__ == "__main__":
    main()
