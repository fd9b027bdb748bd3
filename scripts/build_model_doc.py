"""Assemble docs/model.md from its sections in docs/model/*.md (in a fixed order).

Usage: python scripts/build_model_doc.py [--check]
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["bank", "controller", "mrse", "velocity", "tuning", "stack", "sim"]
HEADER = """# The model: paper -> code

Every equation of Horyna et al., RA-L 2024 (named by its LaTeX label, as in
`\\label{eq:control}`; the source has no rendered numbers), where it lives in the code,
and every choice the paper left open, with its reason. State layout everywhere:
`[x, y, vx, vy, ax, ay]`, SI units, double precision, in the frame L of the UAV
concerned (ENU, axes parallel for all UAVs thanks to magnetometers). This file is
assembled from `docs/model/*.md` by `scripts/build_model_doc.py`; edit the sections.
"""


def build() -> str:
    parts = [HEADER]
    sections = {p.stem: p for p in (ROOT / "docs" / "model").glob("*.md")}
    for name in ORDER + sorted(set(sections) - set(ORDER)):
        if name in sections:
            parts.append(sections[name].read_text().strip() + "\n")
    return "\n".join(parts)


def main() -> int:
    # argparse: an unknown flag (a typo of --check, or --help) must not rewrite the file
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if docs/model.md is stale")
    check = ap.parse_args().check
    text = build()
    target = ROOT / "docs" / "model.md"
    if check:
        if not target.exists() or target.read_text() != text:
            print("docs/model.md is out of date: run python scripts/build_model_doc.py")
            return 1
        return 0
    target.write_text(text)
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
