"""Parameter sweeps over scenarios and seeds, serially, on local processes or on Dask.

A sweep is the Cartesian product of a grid of dotted configuration keys (the same keys
as a scenario's TOML tables, e.g. ``"stack.flocking.d_des"`` or ``"comm.enabled"``) and a list
of seeds. Every (grid point, seed) is one task: it loads the scenario with those
overrides, runs the closed loop and returns the per-world metrics of
:meth:`swarmfly.sim.SimLog.metrics`. Results are one row per (grid point, seed, world),
in task order, so the same sweep gives the same table whatever the backend.

Examples
--------
With and without communication, at three desired neighbour distances d_des of the flocking
law (``formation.spacing`` would only move the initial lattice):

>>> import swarmfly.sweep
>>> grid = {"comm.enabled": [True, False], "stack.flocking.d_des": [11.0, 13.0, 15.0]}
>>> len(swarmfly.sweep.expand_grid(grid)), swarmfly.sweep.parse_seeds(range(4))
(6, [0, 1, 2, 3])
>>> df = swarmfly.sweep.run_sweep(
...     "paper-static-goal", grid, seeds=range(4), backend="processes")  # doctest: +SKIP
>>> df.groupby(list(grid))[["d_n", "sigma_d", "cvr_mean"]].mean()  # doctest: +SKIP
"""

from __future__ import annotations

import itertools
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence, Sized
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._validate import check_bool

__all__ = [
    "SweepTask",
    "check_config_path",
    "check_out_path",
    "check_table_out",
    "config_path",
    "expand_grid",
    "parse_seeds",
    "run_sweep",
    "run_task",
    "toml_text",
    "write_table",
]

BACKENDS = ("serial", "processes", "dask")


@dataclass(frozen=True)
class SweepTask:
    """One point of a sweep: the scenario, its overrides and the seed."""

    index: int
    scenario: Any
    overrides: dict[str, Any]
    seed: int


def parse_seeds(seeds: int | str | Iterable[int]) -> list[int]:
    """Seeds from an int (``4`` -> 0..3), a string (``"0-4,7"``) or an iterable of ints
    (each a seed as :class:`swarmfly.sim.Simulation` takes it: an integer >= 0), none
    given twice and at most :data:`swarmfly.cli.MAX_SEEDS` (100 000). Raises ValueError
    naming ``seeds``."""
    from .cli import MAX_SEEDS
    from .cli import parse_seeds as parse_seed_text
    from .sim._common import check_seed, check_unique_seeds

    if isinstance(seeds, (bool, np.bool_)) or not isinstance(
        seeds, (int, np.integer, str, Iterable)
    ):
        raise ValueError(
            f"seeds: must be a count, a range string or an iterable of integers, got {seeds!r}"
        )
    if isinstance(seeds, (int, np.integer)):
        if seeds <= 0:
            raise ValueError(f"seeds: a count must be > 0, got {seeds}")
        if seeds > MAX_SEEDS:
            raise ValueError(f"seeds: a count must be at most {MAX_SEEDS}, got {seeds}")
        return list(range(int(seeds)))
    if isinstance(seeds, str):
        return parse_seed_text(seeds, "seeds")
    if isinstance(seeds, Sized) and len(seeds) > MAX_SEEDS:
        raise ValueError(f"seeds: at most {MAX_SEEDS} seeds, got {len(seeds)}")
    out = []
    for s in seeds:
        try:
            out.append(check_seed("seeds", s))
        except ValueError:
            raise ValueError(f"seeds: every seed must be an integer >= 0, got {s!r}") from None
        if len(out) > MAX_SEEDS:
            raise ValueError(f"seeds: at most {MAX_SEEDS} seeds, got more")
    if not out:
        raise ValueError("seeds: no seeds given")
    return check_unique_seeds("seeds", out)


#: Most runs (grid points x seeds) one sweep takes: each is a whole flight, so more is a
#: typo or a grid that multiplies out beyond any study (four keys of 100 values are 10^8
#: points), whose task list alone would exhaust the memory before the first run.
MAX_TASKS = 100_000

#: Most worker processes a sweep starts (the pool never starts more than it has tasks).
MAX_WORKERS = 1024


def expand_grid(grid: Mapping[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """Cartesian product of a grid ``{key: [values]}``, in key order then value order.

    ``seed`` is not a grid key: a run's seed is the sweep's ``seeds`` argument. A grid of
    more than :data:`MAX_TASKS` points raises ValueError naming ``grid`` (before building
    any of them).
    """
    if grid is None or (isinstance(grid, Mapping) and not grid):
        return [{}]
    if not isinstance(grid, Mapping):
        raise ValueError(f"grid: must be a mapping of dotted keys to value lists, got {grid!r}")
    keys = list(grid)
    values = []
    for k in keys:
        if not isinstance(k, str) or not k.strip():
            raise ValueError(f"grid: keys must be non-empty dotted key strings, got {k!r}")
        if k == "seed":
            raise ValueError("seed: use seeds=, not the grid (the grid's seed would be ignored)")
        v = grid[k]
        if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or len(v) == 0:
            raise ValueError(f"grid[{k!r}]: must be a non-empty list of values, got {v!r}")
        values.append(check_unique_values(f"grid[{k!r}]", list(v)))
    n_points = math.prod(len(v) for v in values)
    if n_points > MAX_TASKS:
        raise ValueError(
            f"grid: {' x '.join(str(len(v)) for v in values)} = {n_points} points, "
            f"more than the {MAX_TASKS} runs a sweep takes: split it"
        )
    return [dict(zip(keys, combo)) for combo in itertools.product(*values)]


def check_unique_values(name: str, values: list[Any]) -> list[Any]:
    """Return a grid key's ``values`` when none repeats: a repeated value is the same runs
    twice, which would count double in the sweep's means (the rule of repeated seeds,
    :func:`swarmfly.sim._common.check_unique`). Raises ValueError naming ``name``."""
    from .sim._common import check_unique

    return check_unique(name, values, "value")


def run_task(task: SweepTask) -> list[dict[str, Any]]:
    """Run one task and return its rows (one per world); a top-level function so that
    process pools and Dask workers can pickle it."""
    from . import sim

    log = sim.run(task.scenario, seed=task.seed, overrides=task.overrides or None)
    metrics = log.metrics()
    n_worlds = len(next(iter(metrics.values())))
    rows = []
    for b in range(n_worlds):
        row: dict[str, Any] = {"task": task.index, **task.overrides, "seed": task.seed, "world": b}
        for name, values in metrics.items():
            row[name] = np.asarray(values)[b].item()
        rows.append(row)
    return rows


def check_out_path(name: str, path: str | Path, *, directory: bool) -> Path:
    """Prepare, before any run, the place the results go, so that a run never fails at
    its end for want of somewhere to write: an output directory (``directory``) is
    created and must take a file; an output file must not be an existing directory, its
    parent directory is created, and the file must be creatable (a new file is created
    and removed again, an existing one is left untouched). No parent may be a file.
    Raises ValueError naming ``name``, also for the operating system's refusals
    (``OSError``: no such place, read-only, permission denied, ...), and for an empty
    ``path`` (``--out ''`` had saved nothing in silence)."""
    if isinstance(path, str) and not path.strip():
        raise ValueError(f"{name}: must not be empty")
    p = Path(path)
    if directory and p.exists() and not p.is_dir():
        raise ValueError(f"{name}: {p} is a file, not a directory")
    if not directory and p.is_dir():
        raise ValueError(f"{name}: {p} is a directory, not a file")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{name}: {parent} is a file, not a directory")
            break
    try:
        if directory:
            p.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=p):
                pass
        else:
            p.parent.mkdir(parents=True, exist_ok=True)
            if p.exists():
                with p.open("a"):
                    pass
            else:
                p.touch()
                p.unlink()
    except OSError as exc:
        raise ValueError(f"{name}: cannot write to {p}: {exc.strerror or exc}") from None
    return p


def table_format(name: str, path: str | Path) -> str:
    """``"parquet"`` for a ``.parquet`` path (checked: pyarrow must be installed),
    ``"csv"`` for a ``.csv`` one (either case); raises ValueError naming ``name`` before
    any run for any other suffix (``x.xlsx`` had been written as CSV) and when parquet
    cannot be written."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise ValueError(
            f"{name}: the table is written as CSV or Parquet: give a .csv or .parquet path, "
            f"got {os.fspath(path)!r}"
        )
    if suffix == ".csv":
        return "csv"
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise ValueError(
            f"{name}: writing {path} needs pyarrow (pip install pyarrow), or give a .csv path"
        ) from None
    return "parquet"


def config_path(path: str | Path) -> Path:
    """Where :func:`run_sweep` writes the swept scenario beside its table ``path``: the same
    name with ``.toml`` (``sweep.csv`` -> ``sweep.toml``)."""
    return Path(path).with_suffix(".toml")


def check_config_path(name: str, out: str | Path, scenario: Any) -> Path:
    """The scenario file :func:`run_sweep` writes beside the table ``out``
    (:func:`config_path`), checked before any run: it must not be the scenario file being
    swept (``my.toml`` with ``out="my.csv"`` had replaced the user's file, comments lost,
    the ``--set`` values baked in). Raises ValueError naming ``name``."""
    side = config_path(out)
    if isinstance(scenario, (str, os.PathLike)) and Path(scenario).resolve() == side.resolve():
        raise ValueError(
            f"{name}: the sweep writes its scenario beside the table as {side}, which is the "
            f"scenario file being swept ({os.fspath(scenario)}); give the table another name"
        )
    return side


def toml_text(value: Any) -> str:
    """A --set / --grid value as the user typed it: TOML, not Python (true, not True),
    arrays and inline tables included (the scenario writer's own spelling); a value TOML
    writing does not cover (a date) as Python prints it."""
    from .sim.config import _toml_value

    if isinstance(value, np.ndarray):
        value = value.tolist()
    try:
        return _toml_value(value)
    except ValueError:
        return repr(value)


def _csv_cells(table: Any) -> Any:
    """``table`` with its array and table cells (a --grid over ``goal.position`` or over a
    whole table) as TOML text, the spelling ``--grid`` and ``--set`` take back; Python's repr
    (``{'d_des': 11.0}``) had been written. Other columns are left as they are."""
    nested = [
        c
        for c in table.columns
        if table[c].dtype == object
        and table[c].map(lambda v: isinstance(v, (list, dict, np.ndarray))).any()
    ]
    if not nested:
        return table
    out = table.copy()
    for c in nested:
        out[c] = out[c].map(toml_text)
    return out


def check_table_out(name: str, out: str | Path, scenario: Any) -> None:
    """The checks of a sweep's table path before any run, naming ``name``: a writable file
    path (:func:`check_out_path`) ending in ``.csv`` or ``.parquet`` (:func:`table_format`),
    and the scenario file written beside it (:func:`check_config_path`), writable too."""
    check_out_path(name, out, directory=False)
    table_format(name, out)
    check_out_path(name, check_config_path(name, out, scenario), directory=False)


def write_table(
    table: Any, path: str | Path, name: str, header: str | None = None, config: Any = None
) -> list[Path]:
    """Write a sweep's table to ``path``: Parquet for a ``.parquet`` path (array and table
    values as Parquet lists and structs), CSV for a ``.csv`` one (those as their TOML text,
    ``[100.0, 0.0]``, ``{d_des = 11.0}``); with ``config`` (a :class:`swarmfly.sim.SimConfig`) also the scenario
    beside it (:func:`config_path`), after the comment lines of ``header``, so the table
    says what was run. Returns the paths written. An ``OSError`` (disk full, the place
    removed during the sweep, ...) becomes a ValueError naming ``name``."""
    fmt = table_format(name, path)
    written = [Path(path)]
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        if fmt == "parquet":
            table.to_parquet(path, index=False)
        else:
            _csv_cells(table).to_csv(path, index=False)
        if config is not None:
            comments = "".join(f"# {line}\n" for line in (header or "").splitlines())
            written.append(config_path(path))
            written[-1].write_text(comments + config.to_toml())
    except OSError as exc:
        raise ValueError(f"{name}: cannot write {path}: {exc.strerror or exc}") from None
    return written


def check_logged(config: Any, what: str) -> None:
    """Refuse, before it runs, a configuration a command that needs the log's metrics
    (``what``, e.g. ``"a sweep"``) could not score: it would fly the whole flight, then
    fail with no metrics. Raises ValueError naming ``log.enabled`` when the log is off, or
    ``metrics.v_desired`` when CVR's speed is 0 (a controller speed v_D = 0 without it)."""
    if not config.log.enabled:
        raise ValueError(
            f"log.enabled: {what} needs the log for its metrics, so it cannot run with "
            "log.enabled = false; the Python API (swarmfly.sim.Simulation(cfg).run()) "
            "can run without the log"
        )
    _ = config.cvr_v_desired  # raises naming metrics.v_desired


def _check_scenario(scenario: Any, overrides: dict[str, Any]) -> Any:
    from . import sim
    from .sim.config import check_source

    if isinstance(scenario, sim.SimConfig):
        return sim.SimConfig.from_dict(sim.apply_overrides(scenario.to_dict(), overrides))
    check_source("scenario", scenario)
    return sim.load_config(scenario, overrides or None)


def _progress(iterable: Iterable[Any], total: int, enabled: bool, desc: str) -> Iterable[Any]:
    if not enabled:
        return iterable
    from ._progress import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="run")


def run_sweep(
    scenario: Any,
    grid: Mapping[str, Sequence[Any]] | None = None,
    seeds: int | str | Iterable[int] = 1,
    *,
    backend: str = "serial",
    workers: int | None = None,
    client: Any = None,
    progress: bool = True,
    task_fn: Callable[[SweepTask], list[dict[str, Any]]] = run_task,
    out: str | Path | None = None,
) -> Any:
    """Run a scenario over a grid of overrides and a list of seeds.

    Parameters
    ----------
    scenario : str, Path, dict or swarmfly.sim.SimConfig
        A preset name (``"paper-static-goal"``), a TOML file or a configuration.
    grid : mapping of str to sequence, optional
        Dotted configuration keys and the values to sweep; every combination is run.
    seeds : int, str or iterable of int
        ``4`` runs seeds 0..3; ``"0-9"`` and ``[1, 5]`` work too.
    backend : {"serial", "processes", "dask"}
        Where tasks run: this process, a local process pool, or a Dask cluster
        (``client`` if given, else a ``LocalCluster`` with ``workers`` processes).
    workers : int, optional
        Pool size for "processes" and for the local Dask cluster, in [1,
        :data:`MAX_WORKERS`] (default: CPU count); never more than the number of runs.
    client : dask.distributed.Client, optional
        An existing Dask client (e.g. of a cluster); implies ``backend="dask"``.
    progress : bool
        Show a progress bar (tqdm) over tasks.
    task_fn : callable
        The function run per task (default :func:`run_task`); must be picklable for the
        parallel backends.
    out : str or Path, optional
        Also write the table to this file, Parquet for a ``.parquet`` path (needs pyarrow)
        or CSV for a ``.csv`` one, and the scenario (every default spelled out, the grid
        keys at their values before the sweep) beside it as ``.toml``
        (:func:`config_path`). Checked before any run: a ``.csv`` or ``.parquet`` path
        that is not a directory, nor lies under a file.

    Returns
    -------
    pandas.DataFrame
        One row per (grid point, seed, world): the overrides, ``seed``, ``world`` and
        every metric, in task order (identical for every backend).

    Raises
    ------
    ValueError
        Before any run: a bad ``backend``, ``workers``, ``progress``, ``task_fn`` or
        ``out``; a bad grid or seeds (see :func:`expand_grid`, :func:`parse_seeds`); more
        than :data:`MAX_TASKS` runs in all (names ``seeds``); an override that is not a
        valid value of its key (names the key).
    KeyError
        An unknown grid key (names it).
    """
    import pandas as pd

    if client is not None:
        backend = "dask"
    if backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {BACKENDS}, got {backend!r}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS
    ):
        raise ValueError(f"workers: must be an int in [1, {MAX_WORKERS}], got {workers!r}")
    progress = check_bool("progress", progress)
    if not callable(task_fn):
        raise ValueError(f"task_fn: must be callable, got {type(task_fn).__name__}")
    points = expand_grid(grid)
    seed_list = parse_seeds(seeds)
    if out is not None:
        check_table_out("out", out, scenario)
        # the scenario written beside the table, loaded now (not after the runs: a file
        # removed or broken meanwhile would lose the whole table)
        out_config = _check_scenario(scenario, {})
    # Before the per-point checks below, which load a scenario each (~10 ms a point).
    if len(points) * len(seed_list) > MAX_TASKS:
        raise ValueError(
            f"seeds: {len(points)} grid points x {len(seed_list)} seeds = "
            f"{len(points) * len(seed_list)} runs, more than the {MAX_TASKS} a sweep takes: "
            "split it"
        )
    if task_fn is run_task:
        for p in points:  # fail fast, in this process, on unknown or ill-typed keys
            check_logged(_check_scenario(scenario, p), "a sweep")
    tasks = [
        SweepTask(i, scenario, dict(p), s)
        for i, (p, s) in enumerate(itertools.product(points, seed_list))
    ]
    n = len(tasks)
    # Never more processes than tasks: each costs a start-up (an interpreter, an import).
    pool_size = max(1, min(workers or os.cpu_count() or 1, n))
    results: list[list[dict[str, Any]] | None] = [None] * n
    desc = f"sweep ({backend})"
    if backend == "serial":
        for t in _progress(tasks, n, progress, desc):
            results[t.index] = task_fn(t)
    elif backend == "processes":
        with ProcessPoolExecutor(max_workers=pool_size) as pool:
            for t, rows in _progress(zip(tasks, pool.map(task_fn, tasks)), n, progress, desc):
                results[t.index] = rows
    else:
        from dask.distributed import Client, LocalCluster, as_completed

        own = client is None
        if own:
            cluster = LocalCluster(
                n_workers=pool_size,
                threads_per_worker=1,
                processes=True,
                # A free port of the OS's choice: with None the scheduler's HTTP server
                # still takes 8787, and a second sweep (or any dask cluster) running at the
                # same time made it warn and move (an error under -W error).
                dashboard_address=":0",
            )
            client = Client(cluster)
        try:
            futures = client.map(task_fn, tasks, pure=False)
            index = {f.key: t.index for f, t in zip(futures, tasks)}
            for f in _progress(as_completed(futures), n, progress, desc):
                results[index[f.key]] = f.result()
        finally:
            if own:
                client.close()
                cluster.close()
    table = pd.DataFrame([row for rows in results for row in rows or []])
    if out is not None:
        write_table(
            table,
            out,
            "out",
            header=_sweep_header(out, grid, seed_list),
            config=out_config,
        )
    return table


def _sweep_header(
    out: str | Path, grid: Mapping[str, Sequence[Any]] | None, seeds: list[int]
) -> str:
    """The comment lines above a sweep's scenario file: what its table holds and how to
    re-run a row of it."""
    name = config_path(out).name
    keys = ", ".join(grid or {}) or "none"
    return (
        f"swarmfly sweep: the scenario of every row of {Path(out).name}; each row overrides\n"
        f"its grid keys ({keys}) and seed. Seeds: {seeds}.\n"
        f"Re-run one row with: swarmfly run {name} --seeds SEED --set KEY=VALUE ..."
    )
