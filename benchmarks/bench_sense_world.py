"""Instructions per UAV-control-period of everything in a closed-loop step except the stack.

``bench_instructions.py`` counts inside ``SensorSuite::sense`` and ``OnboardStack::step``
only; the rest of a step (the world's dynamics and gust draws, the sensing binding creating
the frame's arrays, the Python assembly of the frame, the runner's checks) is counted here.
The batched loop of issue 6 (``paper-static-goal``, B worlds x 6 UAVs, seed 0, radio range
60 m) is first run natively with the real stack, recording its outputs; then, under
``valgrind --tool=callgrind``, a ``Simulation`` whose stack is a stub replaying those outputs
(so the world flies exactly the same flight and the sensors see exactly the same truth) is
stepped ``--skip`` and ``--skip + --periods`` periods: the difference of the two totals over
``--periods x B x 6`` UAV-periods is the count per UAV-period, start-up and imports cancelled::

    .venv/bin/python benchmarks/bench_sense_world.py              # 40 periods after 20, B = 100

Needs valgrind; two counts per comm mode, about a minute in all at the defaults.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from _callgrind import callgrind_total

CHILD = """
import sys, types
import numpy as np
import swarmfly.sim as sim
mode, comm, periods, worlds, path = sys.argv[1], sys.argv[2] == "on", int(sys.argv[3]), \\
    int(sys.argv[4]), sys.argv[5]
over = {"log.enabled": False, "duration": (periods + 1) * 0.1, "n_worlds": worlds,
        "comm.enabled": comm, "comm.max_range": 60.0}
cfg = sim.load_config("paper-static-goal", over)
NAMES = ("v_cmd", "heading_cmd", "p_est", "v_est", "lam", "n_neighbours")
if mode == "record":
    s = sim.Simulation(cfg, seed=0)
    rec = {n: [] for n in NAMES}
    for _ in range(periods):
        _, out = s.step()
        for n in NAMES:
            rec[n].append(np.array(getattr(out, n)))
    np.savez(path, **{n: np.stack(v) for n, v in rec.items()})
else:
    with np.load(path) as f:
        arrs = {n: f[n][:periods] for n in NAMES}
    outs = [types.SimpleNamespace(**{n: arrs[n][k] for n in NAMES}) for k in range(periods)]

    class Replay:
        needs_frame = True
        k = 0

        def step(self, frame):
            self.k += 1
            return outs[self.k - 1]

    s = sim.Simulation(cfg, seed=0, stack=Replay())
    for _ in range(periods):
        s.step()
"""


#: OpenBLAS's idle worker threads and Python's string-hash seed would make the totals vary
#: from run to run by ~1 % (callgrind counts every thread): one thread, a fixed seed
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


def total(child: Path, comm: str, periods: int, worlds: int, rec: Path, out: Path) -> int:
    """Instructions of one replay run of ``periods`` periods (callgrind's collected total)."""
    return callgrind_total(
        [str(child), "replay", comm, str(periods), str(worlds), str(rec)], out, env=ENV
    )


def main() -> None:
    """Parse the arguments, record, count and print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=40, help="counted periods (default 40)")
    ap.add_argument("--skip", type=int, default=20, help="periods before them (default 20)")
    ap.add_argument("--worlds", type=int, default=100, help="B (default 100)")
    a = ap.parse_args()
    if a.periods < 1 or a.worlds < 1 or a.skip < 1:
        ap.error("--periods, --skip and --worlds must be >= 1")
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed: run `sudo apt-get install -y valgrind`")
    print(
        f"paper-static-goal, B = {a.worlds} x N = 6, periods {a.skip + 1}-{a.skip + a.periods}: "
        "world + sensing + frame + runner, without the stack"
    )
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        child = tmp / "child.py"
        child.write_text(CHILD)
        for comm in ("off", "on"):
            rec = tmp / f"rec_{comm}.npz"
            n_all = a.skip + a.periods
            subprocess.run(
                [sys.executable, str(child), "record", comm, str(n_all), str(a.worlds), str(rec)],
                check=True,
                env=ENV,
            )
            lo = total(child, comm, a.skip, a.worlds, rec, tmp / "cg.lo")
            hi = total(child, comm, n_all, a.worlds, rec, tmp / "cg.hi")
            per = (hi - lo) / (a.periods * a.worlds * 6)
            print(f"   comm {comm:3s}: instructions per UAV-period: {per:8,.0f}")


if __name__ == "__main__":
    main()
