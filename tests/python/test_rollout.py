"""The perfect-sensing C++ rollout of the Vásárhelyi baseline equals stepping its batched
command by hand, and its neighbour grid changes nothing but the cost."""

from __future__ import annotations

import numpy as np
import pytest

import swarmfly
from swarmfly import _core


def lattice(rng, B, N, spacing=13.0):
    side = int(np.ceil(np.sqrt(N)))
    xy = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:N] * spacing
    return np.tile(xy, (B, 1, 1)) + rng.normal(0, 1.0, (B, N, 2)), rng.normal(0, 1.0, (B, N, 2))


def test_one_step_equals_batched_command_and_first_order_response():
    rng = np.random.default_rng(3)
    B, N, dt, tau = 2, 7, 0.1, 0.5
    p0, v0 = lattice(rng, B, N)
    goal = np.array([[150.0, 20.0], [-80.0, 60.0]])
    ctrl = swarmfly.VasarhelyiController()
    hist, v1 = ctrl.rollout(p0, v0, goal, steps=1, dt=dt, tau=tau)
    r = ctrl.params.interaction_radius
    for b in range(B):
        agent, rel_p, rel_v = [], [], []
        for i in range(N):
            for j in range(N):
                d = p0[b, j] - p0[b, i]
                if i != j and np.hypot(*d) <= r:
                    agent.append(i)
                    rel_p.append(d)
                    rel_v.append(v0[b, j] - v0[b, i])
        out = ctrl.command(
            np.array(agent),
            np.array(rel_p),
            np.array(rel_v),
            goal_rel=goal[b] - p0[b],
            own_velocity=v0[b],
        )
        v_expected = v0[b] + (1 - np.exp(-dt / tau)) * (out.v_d - v0[b])
        np.testing.assert_allclose(v1[b], v_expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(hist[1, b], p0[b] + v_expected * dt, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(hist[0], p0)


def _scene(kind, rng):
    if kind == "lattice":
        return lattice(rng, 2, 80)
    if kind == "far_clusters":  # the grid's cells must grow to keep its memory bounded
        p, v = lattice(rng, 2, 80)
        p[:, 40:] += [5000.0, 3000.0]
        return p, v
    # a thin strip 3 km long: the area bound alone would leave too many cells
    p = np.stack([np.arange(120) * 25.0, rng.normal(0.0, 1.0, 120)], -1)[None]
    return p + rng.normal(0, 1.0, p.shape), rng.normal(0, 1.0, p.shape)


@pytest.mark.parametrize("kind", ["lattice", "far_clusters", "strip"])
def test_grid_neighbour_search_equals_ordered_pairs(kind):
    """One grid step equals the batched command over every ordered pair in range, built by
    hand; 40 steps equal the brute-force loop."""
    rng = np.random.default_rng(5)
    p0, v0 = _scene(kind, rng)
    B, N, _ = p0.shape
    goal = np.tile([500.0, 0.0], (B, 1))
    ctrl = swarmfly.VasarhelyiController()
    prm = ctrl.params.to_core()
    _, v1 = _core.vasarhelyi_rollout(prm, p0, v0, goal, 1, 0.1, 0.5, 1, 0)
    r = ctrl.params.interaction_radius
    for b in range(B):
        d = p0[b, None, :, :] - p0[b, :, None, :]  # d[i, j] = p_j - p_i
        near = (np.hypot(d[..., 0], d[..., 1]) <= r) & ~np.eye(N, dtype=bool)
        i, j = np.nonzero(near)
        out = ctrl.command(
            i, d[i, j], v0[b, j] - v0[b, i], goal_rel=goal[b] - p0[b], own_velocity=v0[b]
        )
        v_expected = v0[b] + (1 - np.exp(-0.1 / 0.5)) * (out.v_d - v0[b])
        np.testing.assert_allclose(v1[b], v_expected, rtol=0, atol=1e-12)
    assert near.sum() > N  # the scene has interacting pairs
    brute = _core.vasarhelyi_rollout(prm, p0, v0, goal, 40, 0.1, 0.5, 40, 10_000)
    grid = _core.vasarhelyi_rollout(prm, p0, v0, goal, 40, 0.1, 0.5, 40, 0)
    np.testing.assert_allclose(grid[0], brute[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(grid[1], brute[1], rtol=0, atol=1e-9)


def test_rollout_flies_to_the_goal_without_collisions():
    rng = np.random.default_rng(1)
    p0, v0 = lattice(rng, 1, 9)
    v0[:] = 0.0
    hist, _ = swarmfly.VasarhelyiController().rollout(p0, v0, [[300.0, 0.0]], steps=600)
    centroid = hist[:, 0].mean(axis=1)
    assert np.hypot(*(centroid[-1] - [300.0, 0.0])) < 40.0
    d = np.linalg.norm(hist[:, 0, :, None] - hist[:, 0, None, :], axis=-1)
    d[:, np.arange(9), np.arange(9)] = np.inf
    assert d.min() > 2.0


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(p0=np.zeros((1, 3))), "p0"),
        (dict(v0=np.zeros((1, 2, 2))), "v0"),
        (dict(goal=[[np.nan, 0.0]]), "goal"),
        (dict(steps=-1), "steps"),
        (dict(dt=0.0), "dt"),
        (dict(tau=-1.0), "tau"),
        (dict(record_every=0), "record_every"),
    ],
)
def test_bad_rollout_input_raises(kwargs, field):
    args = (
        dict(p0=np.zeros((1, 3, 2)), v0=np.zeros((1, 3, 2)), goal=[[10.0, 0.0]], steps=5) | kwargs
    )
    with pytest.raises(ValueError, match=f"^{field}"):
        swarmfly.VasarhelyiController().rollout(**args)
