"""swarmfly.metrics against hand-computed cases (every expected value worked out by hand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmfly import metrics as M

S3 = math.sqrt(3.0)


def _still(points, T=3, B=1):
    """Positions (B, T, N, 2) of UAVs that do not move."""
    p = np.asarray(points, dtype=float)
    return np.broadcast_to(p, (B, T, *p.shape)).copy()


def test_cvr_is_centroid_speed_over_v_desired():
    v = np.zeros((2, 4, 3, 2))
    v[0, :, :, :] = [3.0, 4.0]  # everyone at 5 m/s the same way: CVR 1 at v_D = 5
    v[1, :, 0] = [5.0, 0.0]  # two opposite, one still: centroid velocity 0
    v[1, :, 1] = [-5.0, 0.0]
    c = M.cvr(v, 5.0)
    assert c.shape == (2, 4)
    np.testing.assert_allclose(c[0], 1.0)
    np.testing.assert_allclose(c[1], 0.0, atol=1e-15)


def test_cvr_from_positions_and_masked_mean():
    t = np.array([0.0, 0.5, 1.0, 1.5])
    p = np.zeros((1, 4, 2, 2))
    p[0, :, 0, 0] = [0.0, 1.0, 2.0, 2.0]  # agent 0 moves 1 m per 0.5 s, then stops
    p[0, :, 1, 0] = [10.0, 11.0, 12.0, 12.0]
    c = M.cvr_from_positions(p, t, 4.0)
    np.testing.assert_allclose(c, [[0.5, 0.5, 0.0]])
    np.testing.assert_allclose(M.cvr_mean(c), [1.0 / 3.0])
    np.testing.assert_allclose(M.cvr_mean(c, [True, True, False]), [0.5])
    with pytest.raises(ValueError, match="mask"):
        M.cvr_mean(c, [False, False, False])
    with pytest.raises(ValueError, match="v_desired"):
        M.cvr(np.zeros((1, 2, 2, 2)), -1.0)


def test_gabriel_pairs_of_a_rhombus_keep_lattice_edges_only():
    # two equilateral triangles sharing edge 0-1: the long diagonal 2-3 (sqrt 3) is blocked
    pts = [(0.0, 0.0), (1.0, 0.0), (0.5, S3 / 2), (0.5, -S3 / 2)]
    g = M.gabriel_pairs(_still(pts, T=1))[0, 0]
    expected = {(0, 1), (0, 2), (1, 2), (0, 3), (1, 3)}
    got = {(i, j) for i in range(4) for j in range(i + 1, 4) if g[i, j]}
    assert got == expected
    assert np.array_equal(g, g.T) and not g.diagonal().any()
    d_n, sigma = M.neighbour_distance_stats(_still(pts))
    np.testing.assert_allclose(d_n, [1.0])
    np.testing.assert_allclose(sigma, [0.0], atol=1e-12)


def test_neighbour_distance_stats_collinear():
    # points at x = 0, 1, 3: neighbour pairs (0,1) length 1 and (1,2) length 2; (0,2) blocked
    d_n, sigma = M.neighbour_distance_stats(_still([(0.0, 0.0), (1.0, 0.0), (3.0, 0.0)]))
    np.testing.assert_allclose(d_n, [1.5])
    np.testing.assert_allclose(sigma, [0.5])
    # explicit pairs: all three pairs -> distances 1, 2, 3 -> mean 2, std sqrt(2/3)
    allp = np.ones((1, 3, 3, 3), dtype=bool)
    d_n, sigma = M.neighbour_distance_stats(_still([(0, 0), (1, 0), (3, 0)]), pairs=allp)
    np.testing.assert_allclose(d_n, [2.0])
    np.testing.assert_allclose(sigma, [math.sqrt(2.0 / 3.0)])


def test_min_distance_and_collision_onsets():
    # agent 1 passes agent 0 at 0.5 m twice (two onsets), agent 2 stays far
    x1 = np.array([5.0, 0.5, 0.5, 5.0, 0.5, 5.0])
    p = np.zeros((1, 6, 3, 2))
    p[0, :, 1, 0] = x1
    p[0, :, 2, 0] = 100.0
    np.testing.assert_allclose(M.min_pair_distance(p), [0.5])
    assert M.collision_count(p, 1.0).tolist() == [2]
    assert M.collision_count(p, 0.4).tolist() == [0]
    nn = M.nearest_neighbour_distance(p)
    np.testing.assert_allclose(nn[0, :, 2], 100.0 - x1)


def test_lambda_velocity_position_length_nees():
    lam = np.array([[[0.9, 0.8], [0.5, 1.0]]])  # (B=1, T=2, N=2)
    mean, mn = M.lambda_stats(lam)
    np.testing.assert_allclose(mean, [0.8])
    np.testing.assert_allclose(mn, [0.5])
    v = np.zeros((1, 5, 2, 2))
    np.testing.assert_allclose(M.velocity_error(v + np.array([0.3, 0.4]), v), [0.5])
    pe = np.zeros((1, 5, 2, 2))
    pe[0, -1, 0] = [3.0, 4.0]  # agent 0 ends 5 m off, agent 1 exact
    np.testing.assert_allclose(M.final_position_error(pe, np.zeros_like(pe)), [2.5])
    sq = np.array([(0, 0), (1, 0), (1, 1), (0, 1), (0, 0)], dtype=float)
    np.testing.assert_allclose(M.trajectory_length(sq[None, :, None, :]), [[4.0]])
    e = np.array([[1.0, 2.0], [0.0, 3.0]])
    P = np.array([np.diag([1.0, 4.0]), [[2.0, 1.0], [1.0, 2.0]]])
    # second: P^-1 = [[2,-1],[-1,2]]/3 -> e^T P^-1 e = 9 * 2/3 = 6
    np.testing.assert_allclose(M.nees(e, P), [2.0, 6.0])


def test_metrics_are_vectorized_over_worlds():
    rng = np.random.default_rng(3)
    p = rng.normal(0, 10, (3, 4, 5, 2))
    d_n, s = M.neighbour_distance_stats(p)
    for b in range(3):
        d1, s1 = M.neighbour_distance_stats(p[b : b + 1])
        np.testing.assert_allclose([d_n[b], s[b]], [d1[0], s1[0]])
    assert M.min_pair_distance(p).shape == (3,)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="p"):
        M.min_pair_distance(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="P"):
        M.nees(np.zeros((3, 2)), np.zeros((3, 2)))


def test_nees_refuses_covariances_that_are_not_spd_and_skips_missing_ones():
    e = np.array([[1.0, 2.0], [0.0, 3.0], [1.0, 1.0]])
    good = np.diag([1.0, 4.0])
    for bad, what in [
        ([[1.0, 2.0], [2.0, 1.0]], "positive definite"),  # eigenvalues 3 and -1
        ([[1.0, 0.0], [0.0, 0.0]], "positive definite"),  # singular
        ([[1.0, 5.0], [0.0, 1.0]], "symmetric"),
    ]:
        P = np.array([good, good, bad])
        with pytest.raises(ValueError, match=rf"P: must be {what}, matrix \(2,\)"):
            M.nees(e, P)
    # A NaN covariance (no estimate) gives NaN there and leaves the others as they are.
    P = np.array([good, np.full((2, 2), np.nan), [[2.0, 1.0], [1.0, 2.0]]])
    n = M.nees(e, P)
    assert math.isnan(n[1])
    np.testing.assert_allclose(n[[0, 2]], [2.0, 2.0 / 3.0])  # P^-1 = [[2,-1],[-1,2]]/3
    with pytest.raises(ValueError, match="err"):
        M.nees(1.0, 1.0)


def test_masks_and_pairs_must_be_boolean_of_the_right_shape():
    c = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    with pytest.raises(ValueError, match="mask: must be a bool array"):
        M.cvr_mean(c, [0.5, 0.0, 0.0])  # a float is not a truth value
    with pytest.raises(ValueError, match=r"mask: must have shape \(T,\) = \(3,\)"):
        M.cvr_mean(c, np.ones(5, bool))
    np.testing.assert_allclose(M.cvr_mean(c, [1, 0, 1]), [2.0, 5.0])  # 0/1 integers are fine
    p = _still([(0, 0), (13, 0), (26, 0)], T=2)
    with pytest.raises(ValueError, match="pairs: must be a bool array"):
        M.neighbour_distance_stats(p, pairs=np.full((1, 2, 3, 3), 0.3))
    with pytest.raises(ValueError, match="mask"):
        M.neighbour_distance_stats(p, mask=np.ones(5, bool))
    with pytest.raises(ValueError, match="mask"):
        M.lambda_stats(np.ones((1, 3, 2)), np.ones(4, bool))
    with pytest.raises(ValueError, match="mask: selects no sample"):
        M.lambda_stats(np.ones((1, 3, 2)), np.zeros(3, bool))


def test_empty_or_misshapen_inputs_raise_naming_the_array():
    none_t = np.zeros((1, 0, 3, 2))
    with pytest.raises(ValueError, match="p: needs at least 1 time sample"):
        M.min_pair_distance(none_t)
    with pytest.raises(ValueError, match="p_est: needs at least 1 time sample"):
        M.final_position_error(none_t, none_t)
    with pytest.raises(ValueError, match="v_est: needs at least 1 agent"):
        M.velocity_error(np.zeros((1, 2, 0, 2)), np.zeros((1, 2, 0, 2)))
    with pytest.raises(ValueError, match="v: needs at least 1 agent"):
        M.cvr(np.zeros((1, 4, 0, 2)), 5.0)
    with pytest.raises(ValueError, match="lam: needs at least 1 time sample"):
        M.lambda_stats(np.zeros((1, 0, 3)))
    with pytest.raises(ValueError, match=r"lam: must have shape \(B, T, N\)"):
        M.lambda_stats(np.zeros(3))
    with pytest.raises(ValueError, match=r"cvr: must have shape \(B, T\)"):
        M.cvr_mean(np.ones((2, 3, 4)))
    with pytest.raises(ValueError, match="cvr: needs at least 1 time sample"):
        M.cvr_mean(np.zeros((1, 0)))
    # Without a second UAV there is no nearest one: inf, for N = 1 and (empty) N = 0.
    assert M.nearest_neighbour_distance(np.zeros((1, 3, 0, 2))).shape == (1, 3, 0)
    assert np.all(np.isinf(M.nearest_neighbour_distance(np.zeros((2, 3, 1, 2)))))


def test_lambda_stats_leaves_out_missing_samples_and_gives_nan_for_a_world_without_any():
    lam = np.array([[[0.9, np.nan], [0.5, 1.0]], [[np.nan, np.nan], [np.nan, np.nan]]])
    mean, low = M.lambda_stats(lam)  # pytest turns an empty-slice warning into an error
    np.testing.assert_allclose(mean[0], 0.8)
    np.testing.assert_allclose(low[0], 0.5)
    assert math.isnan(mean[1]) and math.isnan(low[1])
    mean, low = M.lambda_stats(lam[:1], mask=[False, True])
    np.testing.assert_allclose([mean[0], low[0]], [0.75, 0.5])


def test_non_finite_truth_is_refused_rather_than_counted_silently():
    # Two UAVs 0.5 m apart for three samples: one collision onset. A NaN or inf at the middle
    # sample would compare as "not close" and split the episode into two onsets. Every
    # position metric refuses it instead, naming the array and the entry.
    p = np.zeros((1, 3, 2, 2))
    p[:, :, 1, 0] = 0.5
    assert M.collision_count(p).tolist() == [1]
    for bad in (np.nan, np.inf):
        q = p.copy()
        q[0, 1, 1, 1] = bad
        for f in (
            M.collision_count,
            M.min_pair_distance,
            M.nearest_neighbour_distance,
            M.pair_distances,
            M.gabriel_pairs,
            M.neighbour_distance_stats,
            M.trajectory_length,
        ):
            with pytest.raises(ValueError, match=r"p: must be finite.* at index \(0, 1, 1, 1\)"):
                f(q)
        with pytest.raises(ValueError, match=r"v_est: must be finite"):
            M.velocity_error(q, p)
        with pytest.raises(ValueError, match=r"p_true: must be finite"):
            M.final_position_error(p, q)
        with pytest.raises(ValueError, match=r"v: must be finite"):
            M.cvr(q, 5.0)


def test_nees_refuses_a_non_finite_error_where_there_is_a_covariance():
    e = np.array([[1.0, 2.0], [np.nan, 0.0], [np.nan, np.nan]])
    P = np.array([np.eye(2), np.eye(2), np.full((2, 2), np.nan)])
    with pytest.raises(ValueError, match=r"err: must be finite where P is .* entry \(1,\)"):
        M.nees(e, P)
    e[1] = [0.0, 3.0]  # entry 2 has no estimate: its NaN error is not read
    n = M.nees(e, P)
    np.testing.assert_allclose(n[:2], [5.0, 9.0])
    assert math.isnan(n[2])


def test_lambda_outside_its_interval_and_a_negative_max_distance_are_refused():
    lam = np.array([[0.5, 0.9], [np.nan, 1.0]])
    assert M.lambda_stats(lam)[1].tolist() == [0.5]
    for bad in (1.5, -0.1, np.inf):
        lam2 = lam.copy()
        lam2[1, 1] = bad
        with pytest.raises(ValueError, match=r"lam: must lie in \[0, 1\] .* at index \(0, 1, 1\)"):
            M.lambda_stats(lam2)
    p = np.zeros((1, 1, 2, 2))
    p[0, 0, 1] = [3.0, 4.0]
    assert M.gabriel_pairs(p)[0, 0, 0, 1]  # no bound by default
    assert not M.gabriel_pairs(p, 4.9)[0, 0, 0, 1] and M.gabriel_pairs(p, 5.0)[0, 0, 0, 1]
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="max_distance"):
            M.gabriel_pairs(p, bad)


def test_metrics_bound_positions_where_squared_distances_still_hold() -> None:
    # Three collinear UAVs: the middle one blocks the outer pair, at any scale inside the
    # bound. At 1e160 every squared distance was inf and the outer pair became an edge.
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])[None]  # (T=1, N=3, 2)
    unit = M.gabriel_pairs(line)[0, 0]
    assert not unit[0, 2] and unit[0, 1] and unit[1, 2]
    np.testing.assert_array_equal(M.gabriel_pairs(line * 1e149)[0, 0], unit)
    for f in (M.gabriel_pairs, M.min_pair_distance, M.trajectory_length):
        with pytest.raises(ValueError, match=r"^p: must be finite and at most 1e150"):
            f(line * 1e160)
    with pytest.raises(ValueError, match=r"^v: must be finite and at most 1e150"):
        M.cvr(np.full((1, 2, 3, 2), 1e308), 5.0)
    # A bound past the float range is no bound (it raised OverflowError from r**2).
    np.testing.assert_array_equal(M.gabriel_pairs(line, max_distance=1e200)[0, 0], unit)


def test_nees_takes_only_nan_for_a_missing_estimate() -> None:
    e = np.ones((2, 2))
    P = np.stack([np.eye(2), np.full((2, 2), np.nan)])
    out = M.nees(e, P)
    assert out[0] == 2.0 and np.isnan(out[1])
    for bad in (np.inf, -np.inf):
        with pytest.raises(ValueError, match=r"^P: must be finite \(or hold a NaN"):
            M.nees(e, np.stack([np.eye(2), np.diag([bad, 1.0])]))


def test_boolean_arrays_are_refused_where_numbers_belong() -> None:
    # A scalar True was refused (check_scalar) but a bool array passed as 0/1: a mask given
    # for a position, a velocity or a state is a mistake to name.
    import swarmfly

    with pytest.raises(ValueError, match=r"^v: must be a real numeric array, got dtype bool"):
        M.cvr(np.ones((1, 2, 3, 2), bool), 5.0)
    with pytest.raises(ValueError, match=r"^x0: must be a real numeric array, got dtype bool"):
        swarmfly.EnhancedMrse(x0=np.ones(6, bool))
    assert M.cvr(np.ones((1, 2, 3, 2), int), 5.0).shape == (1, 2)  # integers still count
