"""Plots of simulated flights (matplotlib): top view, CVR, neighbour distances and lambda.

Each function draws one world of a :class:`swarmfly.sim.SimLog` on the given ``ax`` (a new
figure's when omitted) and returns the Axes, so that panels compose into figures of one's
own. matplotlib is imported on first use and its backend is left as the caller set it
(inline in a notebook, a file backend in a script).

Example
-------
>>> import swarmfly.sim as sim  # doctest: +SKIP
>>> from swarmfly import plots  # doctest: +SKIP
>>> log = sim.Simulation(sim.load_config("paper-static-goal"), seed=0).run()  # doctest: +SKIP
>>> ax = plots.top_view(log)  # doctest: +SKIP
>>> ax.figure.savefig("top.png")  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import metrics as M
from ._validate import check_bool, check_int, check_scalar

if TYPE_CHECKING:  # matplotlib is imported lazily
    from matplotlib.axes import Axes

    from .sim import SimLog

__all__ = ["cvr_over_time", "lambda_over_time", "neighbour_distances", "top_view"]


def _axes(ax: Axes | None, figsize: tuple[float, float]) -> Axes:
    if ax is not None:
        from matplotlib.axes import Axes

        if not isinstance(ax, Axes):
            raise ValueError(f"ax: must be a matplotlib Axes or None, got {type(ax).__name__}")
        return ax
    import matplotlib.pyplot as plt

    # constrained: the axis labels stay inside the figure when it is saved (a 3.5 in high
    # figure had cut its x label off)
    return plt.subplots(figsize=figsize, layout="constrained")[1]


def _checked(log: Any, world: int, name: str = "log") -> int:
    """The world index, after checking that ``log`` is a SimLog with logged samples."""
    from .sim import SimLog

    if not isinstance(log, SimLog):
        raise ValueError(f"{name}: must be a swarmfly.sim.SimLog, got {type(log).__name__}")
    if log["t"].shape[0] == 0:
        raise ValueError(f"{name}: has no logged samples (logging was disabled for this run)")
    B = log["p"].shape[0]
    return check_int("world", world, lo=0, hi=B - 1)


def _d_des(log: SimLog) -> float | None:
    """The flocking law's desired distance of the run (stack mode), else None."""
    if log.config.mode != "stack":
        return None
    from .sim.runner import stack_params
    from .stack import StackParams

    return float(stack_params(StackParams, log.config.stack).flocking.d_des)


def top_view(
    log: SimLog,
    world: int = 0,
    *,
    ax: Axes | None = None,
    snapshots: int = 8,
    title: bool = True,
) -> Axes:
    """True paths of every UAV of one world, seen from above.

    Dots mark the start, circles the end, grey dots the formation at ``snapshots`` evenly
    spaced instants; the static goal is a red star, a moving target's path a dashed red
    line. The title gives the world's d_n and sigma_d (Table II's metrics).

    Parameters
    ----------
    log : SimLog
        A logged run.
    world : int
        Which of its B worlds (default 0).
    ax : matplotlib Axes, optional
        Where to draw (default: a new figure).
    snapshots : int
        Formation snapshots to draw, in [0, 10000] (0: none; one line each: 10**9 of them
        had hung the call); a short log draws each of its samples at most once.
    title : bool
        Put the metrics in the title.
    """
    w = _checked(log, world)
    p = log["p"][w]  # (T, N, 2)
    n_snap = min(check_int("snapshots", snapshots, lo=0, hi=10_000), p.shape[0])
    title = check_bool("title", title)
    ax = _axes(ax, (9.0, 5.0))
    for i in range(p.shape[1]):
        (line,) = ax.plot(p[:, i, 0], p[:, i, 1], lw=1.0)
        ax.plot(*p[0, i], ".", color=line.get_color(), ms=5)
        ax.plot(*p[-1, i], "o", color=line.get_color(), ms=5, mfc="none")
    if n_snap:
        for k in np.linspace(0, p.shape[0] - 1, n_snap).round().astype(int):
            ax.plot(p[k, :, 0], p[k, :, 1], ".", color="0.6", ms=3)
    if log.config.goal.kind == "static":
        ax.plot(*log["goal"][w], "r*", ms=12, label="goal")
    else:
        tp = log["target_p"][w]
        ax.plot(tp[:, 0], tp[:, 1], "r--", lw=1.0, label="target")
    if title:
        m = log.metrics()
        comm = "with" if log.config.comm.enabled else "without"
        ax.set_title(
            f"{comm} communication, seed {log.seed}, world {w}: "
            f"d_n = {m['d_n'][w]:.2f} m, sigma_d = {m['sigma_d'][w]:.2f} m"
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    return ax


def cvr_over_time(
    logs: Mapping[str, Sequence[SimLog]] | Sequence[SimLog],
    world: int = 0,
    *,
    ax: Axes | None = None,
) -> Axes:
    """CVR (eq:cvr) over time, one line per run.

    ``logs`` is a sequence of runs, or a mapping from a label (e.g. "with communication") to
    runs: each label gets one colour, its first run drawn solid and the others faint.
    """
    from .sim import SimLog

    if isinstance(logs, np.ndarray) and logs.ndim == 1:  # an object array of runs
        logs = list(logs)
    if isinstance(logs, SimLog) or not isinstance(logs, (Mapping, Sequence)):
        raise ValueError(
            "logs: must be a sequence of SimLog runs or a mapping of labels to such "
            f"sequences (wrap one run in a list), got {type(logs).__name__}"
        )
    groups = logs if isinstance(logs, Mapping) else {"": logs}
    for label, runs in groups.items():
        if isinstance(runs, SimLog) or not isinstance(runs, Sequence):
            raise ValueError(
                f"logs[{label!r}]: must be a sequence of SimLog runs, got {type(runs).__name__}"
            )
    if not groups or not all(len(v) for v in groups.values()):
        raise ValueError("logs: needs at least one run (and one per label)")
    ax = _axes(ax, (9.0, 4.0))
    for g, (label, runs) in enumerate(groups.items()):
        colour = f"C{g}"
        for j, lg in enumerate(runs):
            w = _checked(lg, world, f"logs[{label!r}][{j}]" if label else f"logs[{j}]")
            ax.plot(
                lg["t"],
                lg.cvr_series()[w],
                color=colour,
                alpha=0.85 if j == 0 else 0.35,
                lw=1.2 if j == 0 else 0.8,
                label=(label or None) if j == 0 else None,
            )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("CVR (eq:cvr)")
    ax.set_ylim(0.0, 1.2)
    ax.grid(alpha=0.3)
    if any(groups):
        ax.legend()
    return ax


def _pair_distance_series(
    p: NDArray[np.float64],
) -> tuple[NDArray[Any], NDArray[Any], NDArray[Any]]:
    """Mean and std over the Gabriel neighbour pairs and the closest pair at each instant,
    ``(T,)`` each."""
    pairs = M.gabriel_pairs(p[None])[0]  # (T, N, N)
    N = p.shape[1]
    sel = pairs & np.triu(np.ones((N, N), dtype=bool), 1)
    d = M.pair_distances(p[None])[0]
    n = sel.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(sel, d, 0.0).sum(axis=(1, 2)) / n
        var = np.where(sel, (d - mean[:, None, None]) ** 2, 0.0).sum(axis=(1, 2)) / n
    upper = np.triu(np.ones((N, N), dtype=bool), 1)
    closest = np.where(upper, d, np.inf).min(axis=(1, 2)) if N > 1 else np.full(len(d), np.nan)
    return np.where(n > 0, mean, np.nan), np.where(n > 0, np.sqrt(var), np.nan), closest


def neighbour_distances(
    log: SimLog,
    world: int = 0,
    *,
    ax: Axes | None = None,
    d_des: float | None = None,
) -> Axes:
    """Distance between neighbours over time: mean +- std over the Gabriel pairs at each
    instant (the pairs d_n and sigma_d pool), the closest pair, and d_des.

    ``d_des`` defaults to the run's ``stack.flocking.d_des`` (stack mode; none is drawn
    otherwise unless given).
    """
    w = _checked(log, world)
    ax = _axes(ax, (9.0, 4.0))
    t, p = log["t"], log["p"][w]
    mean, std, closest = _pair_distance_series(p)
    ax.plot(t, mean, color="C0", lw=1.2, label="neighbour pairs: mean")
    ax.fill_between(t, mean - std, mean + std, color="C0", alpha=0.25, label="+- std")
    ax.plot(t, closest, color="C3", lw=0.8, label="closest pair")
    ref = _d_des(log) if d_des is None else check_scalar("d_des", d_des, positive=True)
    if ref is not None:
        ax.axhline(ref, color="k", ls="--", lw=0.8, label=f"d_des = {ref:g} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)  # a fixed corner had covered the closest pair
    return ax


def lambda_over_time(log: SimLog, world: int = 0, *, ax: Axes | None = None) -> Axes:
    """The MRSE's VIO weight lambda (eq:lambdat) over time: mean and minimum over the UAVs."""
    w = _checked(log, world)
    ax = _axes(ax, (9.0, 3.5))
    t, lam = log["t"], log["lam"][w]
    with np.errstate(invalid="ignore"):
        import warnings

        with warnings.catch_warnings():  # an instant where every lambda is NaN (no estimate)
            warnings.simplefilter("ignore", RuntimeWarning)
            ax.plot(t, np.nanmean(lam, axis=1), color="C2", lw=1.2, label="mean over UAVs")
            ax.plot(t, np.nanmin(lam, axis=1), color="C2", lw=0.8, ls=":", label="minimum")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("lambda (eq:lambdat)")
    ax.set_ylim(0.0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return ax
