"""Instructions per UAV-control-period of the onboard stack and of the sensor suite (callgrind).

Wall time on a shared host moves by 2x within an hour; instruction counts do not. This runs
the batched loop of issue 6 (``paper-static-goal``, B worlds x 6 UAVs, seed 0, radio range
60 m) under ``valgrind --tool=callgrind``, once per counted function and comm mode, counting
only inside that function (``--toggle-collect``), and prints instructions per UAV-period.
Two builds compare exactly by running it on each::

    .venv/bin/python benchmarks/bench_instructions.py               # 100 periods, B = 100
    .venv/bin/python benchmarks/bench_instructions.py --periods 20  # quicker

Needs valgrind (``apt-get install valgrind``); four counts of about 25 s each at the defaults. The counts
cover the first periods of the flight (take-off included), as the scripts of
docs/model/sim.md did.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from _callgrind import callgrind_total

COUNTED = {
    "stack": "swarmfly::OnboardStack::step(*",
    "sensing": "swarmfly::SensorSuite::sense(*",
}

CHILD = """
import sys
import swarmfly.sim as sim
comm, periods, worlds = sys.argv[1] == "on", int(sys.argv[2]), int(sys.argv[3])
over = {"log.enabled": False, "duration": (periods + 1) * 0.1, "n_worlds": worlds,
        "comm.enabled": comm, "comm.max_range": 60.0}
s = sim.Simulation(sim.load_config("paper-static-goal", over), seed=0)
for _ in range(periods):
    s.step()
"""


def count(function: str, comm: str, periods: int, worlds: int, tmp: Path) -> int:
    """Instructions executed inside ``function`` over the run (callgrind's collected total)."""
    child = tmp / "child.py"
    child.write_text(CHILD)
    return callgrind_total(
        [str(child), comm, str(periods), str(worlds)], tmp / "cg.out", toggle_collect=function
    )


def main() -> None:
    """Parse the arguments, count and print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=100, help="control periods (default 100)")
    ap.add_argument("--worlds", type=int, default=100, help="B (default 100)")
    a = ap.parse_args()
    if a.periods < 1 or a.worlds < 1:
        ap.error("--periods and --worlds must be >= 1")
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed: run `sudo apt-get install -y valgrind`")
    uav_periods = a.periods * a.worlds * 6
    print(f"paper-static-goal, B = {a.worlds} x N = 6, {a.periods} periods from take-off")
    with tempfile.TemporaryDirectory() as d:
        for comm in ("off", "on"):
            parts = []
            for name, function in COUNTED.items():
                n = count(function, comm, a.periods, a.worlds, Path(d))
                parts.append(f"{name} {n / uav_periods:8,.0f}")
            print(f"   comm {comm:3s}: instructions per UAV-period: " + ", ".join(parts))


if __name__ == "__main__":
    main()
