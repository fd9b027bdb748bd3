"""Generate swarmfly/_core.pyi from the built module (pybind11-stubgen).

Usage: python scripts/gen_stubs.py [--check]
--check exits 1 (printing a diff) when the committed stubs differ from the module.
"""

from __future__ import annotations

import argparse
import difflib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "swarmfly" / "_core.pyi"


def generate() -> str:
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pybind11_stubgen",
                "swarmfly._core",
                "-o",
                tmp,
                "--numpy-array-use-type-var",
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        return (Path(tmp) / "swarmfly" / "_core.pyi").read_text()


def main() -> int:
    # argparse: an unknown flag (a typo of --check, or --help) must not rewrite the stubs
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail (with a diff) if stale")
    check = ap.parse_args().check
    text = generate()
    if check:
        old = TARGET.read_text() if TARGET.exists() else ""
        if old != text:
            sys.stdout.writelines(
                difflib.unified_diff(
                    old.splitlines(True), text.splitlines(True), "committed", "module"
                )
            )
            print("\nswarmfly/_core.pyi is out of date: run `make stubs`")
            return 1
        return 0
    TARGET.write_text(text)
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
