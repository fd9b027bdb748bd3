"""The one callgrind runner of the instruction-count benchmarks (bench_instructions.py,
bench_sense_world.py): run a child under ``valgrind --tool=callgrind`` and return the total
of instructions it collected."""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path


def callgrind_total(
    args: Sequence[str],
    out_file: Path,
    toggle_collect: str | None = None,
    env: Mapping[str, str] | None = None,
) -> int:
    """Instructions callgrind collected running ``python args...``.

    With ``toggle_collect`` (a function pattern) only those inside that function count.
    """
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out_file}"]
    if toggle_collect is not None:
        cmd.append(f"--toggle-collect={toggle_collect}")
    res = subprocess.run(
        [*cmd, sys.executable, *args],
        capture_output=True,
        text=True,
        check=True,
        env=None if env is None else dict(env),
    )
    m = re.search(r"Collected : (\d+)", res.stderr)
    if m is None:
        raise RuntimeError(f"no callgrind total in valgrind's output:\n{res.stderr[-2000:]}")
    return int(m.group(1))
