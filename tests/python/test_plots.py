"""swarmfly.plots draws what the log holds: the lines carry the logged data and the metrics."""

from __future__ import annotations

import itertools

import matplotlib.pyplot as plt
import numpy as np
import pytest

import swarmfly.sim as sim
from swarmfly import plots


@pytest.fixture(scope="module")
def log() -> sim.SimLog:
    cfg = sim.load_config("paper-static-goal", {"duration": 4.0, "n_worlds": 2})
    return sim.Simulation(cfg, seed=1).run()


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_top_view_draws_each_uav_true_path_and_the_goal(log):
    ax = plots.top_view(log, world=1, snapshots=0)
    p = log["p"][1]
    paths = [ln for ln in ax.lines if len(ln.get_xdata()) == p.shape[0]]
    assert len(paths) == p.shape[1]
    for i, ln in enumerate(paths):
        np.testing.assert_array_equal(ln.get_xdata(), p[:, i, 0])
        np.testing.assert_array_equal(ln.get_ydata(), p[:, i, 1])
    goal = [ln for ln in ax.lines if ln.get_label() == "goal"]
    assert len(goal) == 1 and tuple(goal[0].get_xydata()[0]) == tuple(log["goal"][1])
    m = log.metrics()
    assert f"d_n = {m['d_n'][1]:.2f} m" in ax.get_title()


def _gabriel_by_hand(q: np.ndarray) -> list[float]:
    """Distances of the Gabriel pairs of one instant, by the definition (no UAV k inside the
    circle on diameter ij)."""
    out = []
    for i, j in itertools.combinations(range(len(q)), 2):
        d2 = float(np.sum((q[i] - q[j]) ** 2))
        blocked = any(
            np.sum((q[i] - q[k]) ** 2) + np.sum((q[j] - q[k]) ** 2) < d2 * (1 - 1e-12)
            for k in range(len(q))
            if k not in (i, j)
        )
        if not blocked:
            out.append(np.sqrt(d2))
    return out


def test_neighbour_distances_are_the_gabriel_pair_statistics_pooled_by_d_n(log):
    ax = plots.neighbour_distances(log, world=0)
    mean_line = next(ln for ln in ax.lines if ln.get_label() == "neighbour pairs: mean")
    p = log["p"][0]
    by_hand = [_gabriel_by_hand(p[k]) for k in range(p.shape[0])]
    np.testing.assert_allclose(mean_line.get_ydata(), [np.mean(d) for d in by_hand], rtol=1e-12)
    # pooled over the flight, the same pairs give the paper's d_n
    pooled = np.concatenate([np.asarray(d) for d in by_hand])
    np.testing.assert_allclose(pooled.mean(), log.metrics()["d_n"][0], rtol=1e-12)
    d_des = [ln for ln in ax.lines if ln.get_label().startswith("d_des")]
    assert len(d_des) == 1 and d_des[0].get_ydata()[0] == 13.0  # the preset's d_des


def test_cvr_and_lambda_lines_carry_the_logged_series(log):
    ax = plots.cvr_over_time({"a": [log, log]}, world=1)
    assert len(ax.lines) == 2
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), log.cvr_series()[1])
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a"]
    ax = plots.lambda_over_time(log, world=1)
    lam = log["lam"][1]
    ok = ~np.isnan(lam).all(axis=1)
    np.testing.assert_array_equal(ax.lines[1].get_ydata()[ok], np.nanmin(lam[ok], axis=1))


def test_bad_input_names_the_argument(log):
    with pytest.raises(ValueError, match=r"^world: "):
        plots.top_view(log, world=2)
    with pytest.raises(ValueError, match=r"^world: "):
        plots.neighbour_distances(log, world=-1)
    with pytest.raises(ValueError, match=r"^log: must be a swarmfly\.sim\.SimLog"):
        plots.top_view(log.arrays)
    with pytest.raises(ValueError, match=r"^logs: needs at least one run"):
        plots.cvr_over_time([])
    with pytest.raises(ValueError, match=r"^logs\['x'\]\[0\]: must be a swarmfly"):
        plots.cvr_over_time({"x": [None]})
    with pytest.raises(ValueError, match=r"^snapshots: "):
        plots.top_view(log, snapshots=-1)
    # one line per snapshot: 10**9 of them had hung the call
    with pytest.raises(ValueError, match=r"^snapshots: must be an integer in \[0, 10000\]"):
        plots.top_view(log, snapshots=10**9)
    # the default 8 on a log of fewer samples draws each once (a cap at T had refused it)
    short = sim.run("paper-static-goal", seed=0, overrides={"duration": 0.3})
    assert len(plots.top_view(short).lines) == 3 * 6 + 3 + 1  # paths, ends, 3 snapshots, goal
    with pytest.raises(ValueError, match=r"^ax: must be a matplotlib Axes"):
        plots.top_view(log, ax=3)
    with pytest.raises(ValueError, match=r"^title: must be a bool"):
        plots.top_view(log, title="no")
    with pytest.raises(ValueError, match=r"^logs: must be a sequence of SimLog runs"):
        plots.cvr_over_time(log)  # one run, not wrapped in a list
    with pytest.raises(ValueError, match=r"^logs: must be a sequence"):
        plots.cvr_over_time(None)
    with pytest.raises(ValueError, match=r"^d_des: must be > 0"):
        plots.neighbour_distances(log, d_des=-1.0)
    with pytest.raises(ValueError, match=r"^d_des: must be a real number"):
        plots.neighbour_distances(log, d_des="x")
    off = sim.load_config("paper-static-goal", {"duration": 0.3, "log.enabled": False})
    with pytest.raises(ValueError, match=r"^log: has no logged samples"):
        plots.lambda_over_time(sim.Simulation(off, seed=0).run())


def test_closest_pair_line_reaches_the_logged_minimum_distance(log):
    ax = plots.neighbour_distances(log, world=1)
    closest = next(ln for ln in ax.lines if ln.get_label() == "closest pair").get_ydata()
    assert closest.min() == pytest.approx(log.metrics()["min_distance"][1], rel=1e-12)
