"""Command line of swarmfly: list the packaged scenario presets, print a scenario with
every default filled in, run one over seeds (printing its metrics, saving its logs), or
sweep a grid of configuration keys over seeds (serially, on local processes or on Dask).

Examples
--------
::

    swarmfly presets                                  # list the packaged scenarios
    swarmfly show paper-static-goal                   # print a preset with every default
    swarmfly run paper-static-goal --seeds 0-4 --out results/static
    swarmfly run my.toml --seeds 0,3 --set comm.enabled=true --set n_agents=10
    # with and without communication, at three desired neighbour distances d_des
    swarmfly sweep paper-static-goal --grid "comm.enabled=[true,false]" \\
        --grid "stack.flocking.d_des=[11.0,13.0,15.0]" --seeds 0-3 --backend processes \\
        --out sweep.csv
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import textwrap
import tomllib
from typing import Any

__all__ = ["MAX_SEEDS", "main", "parse_seeds"]


#: Most seeds one ``--seeds`` spec (or :func:`swarmfly.sweep.parse_seeds`) may give: each
#: seed is a whole flight, so more is a typo (``0-1000000000`` for ``0-10``), refused
#: before the list is built rather than exhausting the memory.
MAX_SEEDS = 100_000

_SEED_PART = re.compile(r"(-?[0-9]+)(?:-(-?[0-9]+))?")


def parse_seeds(text: str, name: str = "--seeds") -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3,7"``; ``"5"``; ranges and seeds mixed (``"0-4,7"``).

    Seeds are integers in ``[0, 2**63 - 1]``, none given twice, at most :data:`MAX_SEEDS`
    (100 000) in all (counted before any list is built). Raises ValueError naming
    ``name`` (the option or argument the text came from).
    """
    if not isinstance(text, str):
        raise ValueError(f"{name}: expected e.g. 0-4 or 0,3,7, got {text!r}")
    from .sim._common import SEED_MAX, check_unique_seeds

    spans: list[tuple[int, int]] = []
    for part in text.split(","):
        m = _SEED_PART.fullmatch(part.strip())
        if m is None:
            raise ValueError(f"{name}: expected e.g. 0-4 or 0,3,7, got {text!r}")
        lo = int(m.group(1))
        hi = lo if m.group(2) is None else int(m.group(2))
        if lo < 0 or hi < 0:
            raise ValueError(f"{name}: seeds must be >= 0, got {text!r}")
        if hi > SEED_MAX:
            raise ValueError(f"{name}: seeds must be <= 2**63 - 1, got {text!r}")
        if hi < lo:
            raise ValueError(f"{name}: expected e.g. 0-4 or 0,3,7 (a range runs up), got {text!r}")
        spans.append((lo, hi))
    count = sum(hi - lo + 1 for lo, hi in spans)
    if count > MAX_SEEDS:
        raise ValueError(
            f"{name}: {text!r} gives {count} seeds, more than the limit of {MAX_SEEDS} "
            "(each seed is a whole flight)"
        )
    return check_unique_seeds(name, [s for lo, hi in spans for s in range(lo, hi + 1)])


def _parse_set(items: list[str], option: str = "--set", unique: bool = False) -> dict[str, Any]:
    """``KEY=VALUE`` items (TOML values) as a dict; with ``unique`` a key given twice is
    an error (a grid axis cannot be given twice), else the last one wins."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"{option}: expected KEY=VALUE, got {item!r}")
        key, val = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ValueError(f"{option}: expected KEY=VALUE with a non-empty KEY, got {item!r}")
        if unique and key in out:
            raise ValueError(f"{option}: {key} given twice")
        try:
            out[key] = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = val  # a bare string
    return out


def _cmd_presets(_: argparse.Namespace) -> int:
    from .sim.config import list_presets, preset_path

    for name, desc in list_presets().items():
        print(f"{name:24s} {desc}")
        print(f"{'':24s} {preset_path(name)}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from .sim.config import load_config

    cfg = load_config(args.scenario, _parse_set(args.set))
    print(cfg.to_toml(), end="")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    import numpy as np

    from .metrics import summary
    from .sim.config import load_config
    from .sim.runner import Simulation
    from .sweep import check_logged, check_out_path

    base = _parse_set(args.set)
    if args.seeds is not None:
        _refuse_seed_override(base, "when --seeds is given")
    cfg = load_config(args.scenario, base)
    check_logged(cfg, "swarmfly run")
    seeds = [cfg.seed] if args.seeds is None else parse_seeds(args.seeds)
    out = None if args.out is None else check_out_path("--out", args.out, directory=True)
    rows: dict[str, list[Any]] = {}
    for seed in seeds:
        log = Simulation(cfg, seed=seed).run(
            progress=not args.quiet, desc=f"{cfg.name} seed {seed}"
        )
        m = log.metrics()
        for k, v in m.items():
            rows.setdefault(k, []).append(np.asarray(v))
        line = ", ".join(f"{k}={float(np.mean(v)):.3g}" for k, v in m.items())
        print(f"seed {seed}: {line}  [{log.real_time_factor:.0f}x real time]")
        if out is not None:
            try:
                paths = log.save(out)
            except OSError as exc:
                raise ValueError(f"--out: cannot write to {out}: {exc.strerror or exc}") from None
            for p in paths:
                print(f"  wrote {p}")
    if len(seeds) > 1:
        print(f"over seeds {args.seeds} (mean +- std over seeds and worlds):")
        print(summary({k: np.concatenate([np.ravel(x) for x in v]) for k, v in rows.items()}))
    return 0


def _grid_summary(table: Any, grid: dict[str, list[Any]], metrics: list[str]) -> str:
    """Mean and std of the metrics per grid point, in the grid's order. An array or table
    value (``goal.position=[[100.0,0.0],...]``) is shown, and grouped, by its TOML text:
    pandas cannot group by a list."""
    from .sweep import _csv_cells

    keys = _csv_cells(table[list(grid)])
    stats = table[metrics].groupby([keys[k] for k in grid], sort=False).agg(["mean", "std"])
    return str(stats.to_string())


def _refuse_seed_override(base: dict[str, Any], why: str) -> None:
    """``--set seed=...`` where --seeds decides the seeds: it would be ignored in silence."""
    if "seed" in base:
        raise ValueError(f"--set: seed is ignored {why}; give the seeds with --seeds")


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import (
        check_table_out,
        check_unique_values,
        config_path,
        run_sweep,
        toml_text,
    )

    grid = _parse_set(args.grid, "--grid", unique=True)
    if args.out is not None:  # the checks run_sweep makes, named as the option
        check_table_out("--out", args.out, args.scenario)
    for key, values in grid.items():
        if not isinstance(values, list):
            example = "[true, false]" if isinstance(values, bool) else f"[{toml_text(values)}, ...]"
            raise ValueError(
                f"--grid: {key} needs a TOML array, e.g. {key}={example}, got {toml_text(values)}"
            )
        check_unique_values(f"--grid: {key}", values)
    base = _parse_set(args.set)
    _refuse_seed_override(base, "by a sweep, which runs the seeds of --seeds (default 0-3)")
    both = sorted(set(base) & set(grid))
    if both:
        raise ValueError(f"--set: {both[0]} is swept by --grid too; give it in one of them")
    scenario = args.scenario
    if base:  # the scenario with the overrides, checked (keys, values) before any run
        from .sim import load_config

        scenario = load_config(args.scenario, base)
    table = run_sweep(
        scenario,
        grid,
        seeds=args.seeds,
        backend=args.backend,
        workers=args.workers,
        progress=not args.quiet,
        out=args.out,
    )
    metrics = [c for c in ("d_n", "sigma_d", "cvr_mean", "lambda_mean", "collisions") if c in table]
    if grid:
        print(_grid_summary(table, grid, metrics))
    else:
        print(table[metrics].agg(["mean", "std"]).to_string())
    if args.out:
        print(f"wrote {args.out} and the scenario beside it, {config_path(args.out)}")
    return 0


def _help_texts() -> tuple[str, str]:
    """The parser's description (the module docstring's first paragraph) and epilog (its
    examples, the literal block after ``::``), so ``--help`` and the docs say the same."""
    doc = __doc__ or ""
    description = doc.split("\n\n", 1)[0].strip()
    examples = textwrap.dedent(doc.split("::\n", 1)[1]).strip() if "::\n" in doc else ""
    return description, f"examples:\n{textwrap.indent(examples, '  ')}" if examples else ""


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("swarmfly")
    except PackageNotFoundError:  # a source tree that was never installed
        return "unknown"


def _parser() -> argparse.ArgumentParser:
    description, epilog = _help_texts()
    ap = argparse.ArgumentParser(
        prog="swarmfly",
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("presets", help="list the packaged scenario presets")
    p.set_defaults(func=_cmd_presets)
    p = sub.add_parser("show", help="print a scenario with every default filled in")
    p.add_argument("scenario", help="preset name or path to a TOML file")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a dotted key before showing, TOML value syntax (e.g. n_agents=10)",
    )
    p.set_defaults(func=_cmd_show)
    p = sub.add_parser("run", help="run a scenario over seeds, print metrics, save logs")
    p.add_argument("scenario", help="preset name or path to a TOML file")
    p.add_argument(
        "--seeds",
        default=None,
        help=f"e.g. 0-4 or 0,3,7, at most {MAX_SEEDS} seeds (default: the scenario's own seed)",
    )
    p.add_argument("--out", default=None, help="directory for .npz/.toml(/.parquet) logs")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a dotted key, TOML value syntax (e.g. comm.enabled=true)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser("sweep", help="run a scenario over a grid of keys and seeds, in parallel")
    p.add_argument("scenario", help="preset name or path to a TOML file")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=[V1,V2,...]",
        help="a dotted key and the TOML array of values to sweep (repeatable)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a dotted key at every grid point, as for run (e.g. n_worlds=8)",
    )
    p.add_argument(
        "--seeds", default="0-3", help=f"e.g. 0-9 or 0,3,7, at most {MAX_SEEDS} seeds (default 0-3)"
    )
    p.add_argument("--backend", default="processes", choices=["serial", "processes", "dask"])
    p.add_argument("--workers", type=int, default=None, help="pool size (default: CPU count)")
    p.add_argument(
        "--out",
        default=None,
        help="file for the table, one row per (grid point, seed, world): a .csv path, or .parquet "
        "for Parquet; the scenario is written beside it as .toml",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)
    return ap


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args))
    except BrokenPipeError:
        raise
    except (ValueError, KeyError, OSError) as exc:
        # OSError: a file the command reads or writes (its --out is checked first and
        # named, see check_out_path); one line, no traceback.
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"swarmfly: error: {msg}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``swarmfly`` command (``[project.scripts]``).

    Returns the exit status: 0, 2 for an error (printed as one line naming the key or
    option), 141 (128 + SIGPIPE, as a shell reports it) when the reader of the output went
    away (``swarmfly presets | head -1``), which ends the command quietly.
    """
    try:
        rc = _run(argv)
        sys.stdout.flush()  # a closed pipe shows here rather than at interpreter exit
        return rc
    except BrokenPipeError:
        # The standard recipe: point stdout at devnull so that the interpreter's own
        # flush at exit does not fail again (and print "Exception ignored ...").
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):  # stdout without a file descriptor
            pass
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
