"""Metrics the paper reports, computed from ground truth (sec. III), vectorized over worlds.

Array conventions: positions and velocities are ``(B, T, N, 2)`` (worlds, time samples,
agents, xy), scalars per agent ``(B, T, N)``; every metric returns one value per world
``(B,)`` (or a time series ``(B, T)``), so many seeds are evaluated at once.

* CVR (eq:cvr): ``|d/dt p_c| / v_D`` with ``p_c`` the swarm centroid.
* d_n and sigma_d: mean and standard deviation of the distance over *neighbour pairs*.
  The paper defines d_n as "an average distance between all pairs of UAVs considered as
  neighbors" without saying how neighbours are decided. Here a pair is a neighbour pair
  at an instant when it is an edge of the Gabriel graph of the true positions (no third
  UAV inside the circle whose diameter is the pair): in the paper's triangle lattice
  (eq:position_error's triangle sub-formations) these are exactly the lattice edges,
  the pairs the controller spaces at d_des, while second neighbours (13 sqrt(3) m
  across a lattice cell) are excluded. Distances are pooled over pairs and time.
* Collisions: onsets of a pair's distance dropping below ``collision_distance``.
* NEES: ``e^T P^-1 e`` of a filter's error against truth.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import MAGNITUDE_MAX, as_array, as_bool_array, check_scalar

__all__ = [
    "collision_count",
    "cvr",
    "cvr_from_positions",
    "cvr_mean",
    "final_position_error",
    "gabriel_pairs",
    "lambda_stats",
    "min_pair_distance",
    "nearest_neighbour_distance",
    "nees",
    "neighbour_distance_stats",
    "pair_distances",
    "trajectory_length",
    "velocity_error",
]


def _pos(name: str, p: ArrayLike, *, min_t: int = 0, min_n: int = 0) -> NDArray[np.float64]:
    """``p`` as a ``(B, T, N, 2)`` array (a ``(T, N, 2)`` one is one world), with at least
    ``min_t`` samples and ``min_n`` agents: a mean or an extreme over none has no value.

    Every entry must be finite and at most :data:`MAGNITUDE_MAX` in magnitude: these are truth (or a stack's estimates, which are always
    finite), and a NaN would not act alike in every metric (a distance compared with NaN is
    never below the collision distance, so a collision running through a NaN sample would
    count as two onsets)."""
    arr = as_array(name, p, finite=False)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 2:
        raise ValueError(f"{name}: must have shape (B, T, N, 2), got {arr.shape}")
    # At most MAGNITUDE_MAX as everywhere: beyond it a squared distance overflows to inf and
    # the Gabriel test, which compares sums of them, kept every pair.
    if not (np.abs(arr) <= MAGNITUDE_MAX).all():
        bad = tuple(int(k) for k in np.argwhere(~(np.abs(arr) <= MAGNITUDE_MAX))[0])
        raise ValueError(
            f"{name}: must be finite and at most 1e150 in magnitude (a squared norm overflows "
            f"beyond), got {arr[bad]!r} at index {bad} (world, sample, agent, axis)"
        )
    if arr.shape[1] < min_t:
        raise ValueError(
            f"{name}: needs at least {min_t} time sample{'s' * (min_t > 1)} (T), got shape {arr.shape}"
        )
    if arr.shape[2] < min_n:
        raise ValueError(
            f"{name}: needs at least {min_n} agent{'s' * (min_n > 1)} (N), got shape {arr.shape}"
        )
    return arr


def _time_mask(mask: ArrayLike, B: int, T: int) -> NDArray[np.bool_]:
    """A time-sample mask ``(T,)`` (all worlds) or ``(B, T)``, broadcast to ``(B, T)``."""
    m = as_bool_array("mask", mask)
    if m.shape not in ((T,), (1, T), (B, T)):
        raise ValueError(
            f"mask: must have shape (T,) = ({T},) or (B, T) = ({B}, {T}), got {m.shape}"
        )
    return np.broadcast_to(m, (B, T))


def cvr(v: ArrayLike, v_desired: float) -> NDArray[np.float64]:
    """Cluster Velocity Ratio over time (eq:cvr) from true velocities.

    ``d/dt p_c`` of the centroid ``p_c = mean_i p_i`` is exactly ``mean_i v_i``.

    Parameters
    ----------
    v : (B, T, N, 2)
        True velocities [m/s].
    v_desired : float
        v_D, the desired maximal group velocity [m/s] (> 0).

    Returns
    -------
    (B, T) float64
    """
    v = _pos("v", v, min_n=1)
    vd = check_scalar("v_desired", v_desired, positive=True)
    vc = v.mean(axis=2)
    return np.hypot(vc[..., 0], vc[..., 1]) / vd


def cvr_from_positions(p: ArrayLike, t: ArrayLike, v_desired: float) -> NDArray[np.float64]:
    """CVR from centroid positions by finite differences, ``(B, T - 1)`` (for logged GNSS-like data)."""
    p = _pos("p", p, min_n=1)
    t = as_array("t", t, (p.shape[1],))
    vd = check_scalar("v_desired", v_desired, positive=True)
    pc = p.mean(axis=2)
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError("t: must be strictly increasing")
    vel = np.diff(pc, axis=1) / dt[None, :, None]
    return np.hypot(vel[..., 0], vel[..., 1]) / vd


def cvr_mean(c: ArrayLike, mask: ArrayLike | None = None) -> NDArray[np.float64]:
    """Mean CVR per world over the samples where ``mask`` (``(B, T)`` or ``(T,)`` bool) is true.

    ``c`` is a CVR series ``(B, T)`` (or ``(T,)``, one world) with T >= 1, as :func:`cvr`
    returns it.
    """
    c = as_array("cvr", c)
    if c.ndim == 1:
        c = c[None]
    if c.ndim != 2:
        raise ValueError(f"cvr: must have shape (B, T) or (T,), got {c.shape}")
    if c.shape[1] == 0:
        raise ValueError(f"cvr: needs at least 1 time sample (T), got shape {c.shape}")
    if mask is None:
        return c.mean(axis=1)
    m = _time_mask(mask, *c.shape)
    n = m.sum(axis=1)
    if np.any(n == 0):
        raise ValueError("mask: selects no sample in some world")
    return np.where(m, c, 0.0).sum(axis=1) / n


def pair_distances(p: ArrayLike) -> NDArray[np.float64]:
    """Distances between all pairs, ``(B, T, N, N)`` (zero diagonal)."""
    p = _pos("p", p)
    d = p[..., None, :, :] - p[..., :, None, :]
    return np.hypot(d[..., 0], d[..., 1])


def gabriel_pairs(p: ArrayLike, max_distance: float = np.inf) -> NDArray[np.bool_]:
    """Neighbour pairs: the Gabriel graph of the positions at each instant, ``(B, T, N, N)`` bool.

    ``(i, j)`` is an edge iff ``|p_i - p_k|^2 + |p_j - p_k|^2 >= |p_i - p_j|^2`` for every
    other ``k`` (no UAV inside the circle on diameter ``ij``) and ``|p_i - p_j| <=
    max_distance`` (> 0; default inf, no bound). Symmetric, false on the diagonal.
    Computed in time chunks (``O(N^3)``).
    """
    p = _pos("p", p)
    r = check_scalar("max_distance", max_distance, positive=True, allow_inf=True)  # inf: no bound
    B, T, N, _ = p.shape
    out = np.zeros((B, T, N, N), dtype=bool)
    chunk = max(1, int(4_000_000 // max(1, B * N**3)))
    eye = np.eye(N, dtype=bool)
    for s in range(0, T, chunk):
        q = p[:, s : s + chunk]
        d = q[..., None, :, :] - q[..., :, None, :]
        d2 = d[..., 0] ** 2 + d[..., 1] ** 2  # (B, t, N, N)
        # blocked[i, j] = any_k d2[i, k] + d2[j, k] < d2[i, j]
        s2 = d2[..., :, None, :] + d2[..., None, :, :]  # (B, t, i, j, k)
        blocked = (s2 < d2[..., None] * (1.0 - 1e-12)).any(axis=-1)
        edge = ~blocked & ~eye & (d2 <= r * r)  # r * r: inf beyond 1e154, not OverflowError
        out[:, s : s + chunk] = edge
    return out


def neighbour_distance_stats(
    p: ArrayLike, pairs: ArrayLike | None = None, mask: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """d_n and sigma_d per world: mean and std of the distance over neighbour pairs.

    Parameters
    ----------
    p : (B, T, N, 2)
        True positions.
    pairs : (B, T, N, N) bool, optional
        Which pairs are neighbours; default :func:`gabriel_pairs`. Each unordered pair
        counts once (upper triangle).
    mask : (B, T) or (T,) bool, optional
        Time samples to include (default all).

    Returns
    -------
    d_n, sigma_d : (B,) float64
        Pooled over pairs and samples (NaN for a world without any pair).
    """
    p = _pos("p", p)
    B, T, N, _ = p.shape
    prs = gabriel_pairs(p) if pairs is None else as_bool_array("pairs", pairs)
    if prs.shape != (B, T, N, N):
        raise ValueError(f"pairs: must have shape {(B, T, N, N)}, got {prs.shape}")
    sel = prs & np.triu(np.ones((N, N), dtype=bool), 1)
    if mask is not None:
        sel = sel & _time_mask(mask, B, T)[:, :, None, None]
    d = pair_distances(p)
    n = sel.sum(axis=(1, 2, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(sel, d, 0.0).sum(axis=(1, 2, 3)) / n
        var = np.where(sel, (d - mean[:, None, None, None]) ** 2, 0.0).sum(axis=(1, 2, 3)) / n
    return np.where(n > 0, mean, np.nan), np.where(n > 0, np.sqrt(var), np.nan)


def _upper_distances(p: NDArray[np.float64]) -> NDArray[np.float64]:
    N = p.shape[2]
    i, j = np.triu_indices(N, 1)
    d = p[:, :, j] - p[:, :, i]
    return np.hypot(d[..., 0], d[..., 1])  # (B, T, P)


def min_pair_distance(p: ArrayLike) -> NDArray[np.float64]:
    """Smallest distance between any two UAVs over the whole run, ``(B,)`` (inf if N < 2)."""
    p = _pos("p", p, min_t=1)
    if p.shape[2] < 2:
        return np.full(p.shape[0], np.inf)
    return _upper_distances(p).min(axis=(1, 2))


def nearest_neighbour_distance(p: ArrayLike) -> NDArray[np.float64]:
    """Distance of each UAV to its nearest other UAV, ``(B, T, N)`` (inf if N < 2)."""
    p = _pos("p", p)
    if p.shape[2] < 2:
        return np.full(p.shape[:3], np.inf)
    d = pair_distances(p)
    N = d.shape[-1]
    d[..., np.arange(N), np.arange(N)] = np.inf
    return d.min(axis=-1)


def collision_count(p: ArrayLike, collision_distance: float = 1.0) -> NDArray[np.int64]:
    """Number of collisions per world, ``(B,)``.

    A collision is an onset: a pair whose distance is below ``collision_distance`` [m] at
    a sample and was not at the previous one (or at the first sample). Default 1 m: the
    X500's span with propellers is about 0.65 m, so below 1 m two UAVs touch.
    """
    p = _pos("p", p)
    r = check_scalar("collision_distance", collision_distance, positive=True)
    if p.shape[2] < 2:
        return np.zeros(p.shape[0], dtype=np.int64)
    close = _upper_distances(p) < r
    prev = np.concatenate([np.zeros_like(close[:, :1]), close[:, :-1]], axis=1)
    return (close & ~prev).sum(axis=(1, 2)).astype(np.int64)


def lambda_stats(
    lam: ArrayLike, mask: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean and minimum fusion coefficient lambda (eq:lambda) per world over agents and time.

    ``lam`` is ``(B, T, N)`` (or ``(T, N)``, one world) with T, N >= 1; ``mask`` selects time
    samples ``(B, T)`` or ``(T,)``. NaN entries (no estimate) are left out; a world left with
    none gives NaN. Any other entry must lie in [0, 1].
    """
    lam = as_array("lam", lam, finite=False)
    if lam.ndim == 2:
        lam = lam[None]
    if lam.ndim != 3:
        raise ValueError(f"lam: must have shape (B, T, N) or (T, N), got {lam.shape}")
    if lam.shape[1] == 0 or lam.shape[2] == 0:
        raise ValueError(f"lam: needs at least 1 time sample and 1 agent, got shape {lam.shape}")
    valid = ~np.isnan(lam)
    # lambda lies in [0, 1] (eq:lambda); inf or a value outside is not a fusion coefficient.
    out = valid & ~((lam >= 0.0) & (lam <= 1.0))
    if out.any():
        bad = tuple(int(k) for k in np.argwhere(out)[0])
        raise ValueError(
            f"lam: must lie in [0, 1] (NaN: no estimate), got {lam[bad]!r} at index {bad}"
        )
    if mask is not None:
        m = _time_mask(mask, *lam.shape[:2])
        if np.any(m.sum(axis=1) == 0):
            raise ValueError("mask: selects no sample in some world")
        valid &= m[..., None]
    # nanmean and nanmin with the same sums, without their empty-slice warning.
    n = valid.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(valid, lam, 0.0).sum(axis=(1, 2)) / n
    low = np.where(valid, lam, np.inf).min(axis=(1, 2))
    return np.where(n > 0, mean, np.nan), np.where(n > 0, low, np.nan)


def velocity_error(v_est: ArrayLike, v_true: ArrayLike) -> NDArray[np.float64]:
    """Mean self-estimate velocity error ``|v_est - v_true|`` per world (Table IV's v_e), ``(B,)``."""
    a, b = _pos("v_est", v_est, min_t=1, min_n=1), _pos("v_true", v_true)
    if a.shape != b.shape:
        raise ValueError(f"v_est: shape {a.shape} differs from v_true {b.shape}")
    e = a - b
    return np.hypot(e[..., 0], e[..., 1]).mean(axis=(1, 2))


def final_position_error(p_est: ArrayLike, p_true: ArrayLike) -> NDArray[np.float64]:
    """Final self-position error (Table IV's p_e) per world, mean over agents, ``(B,)``.

    Both in each agent's frame L (so ``p_true`` is world position minus start position).
    """
    a, b = _pos("p_est", p_est, min_t=1, min_n=1), _pos("p_true", p_true)
    if a.shape != b.shape:
        raise ValueError(f"p_est: shape {a.shape} differs from p_true {b.shape}")
    e = a[:, -1] - b[:, -1]
    return np.hypot(e[..., 0], e[..., 1]).mean(axis=1)


def trajectory_length(p: ArrayLike) -> NDArray[np.float64]:
    """Length of each UAV's path, ``(B, N)`` (Table IV's l_t is its mean over agents)."""
    p = _pos("p", p)
    d = np.diff(p, axis=1)
    return np.hypot(d[..., 0], d[..., 1]).sum(axis=1)


def nees(err: ArrayLike, P: ArrayLike) -> NDArray[np.float64]:
    """Normalized Estimation Error Squared ``e^T P^-1 e`` over any leading shape.

    Parameters
    ----------
    err : (..., d)
        Estimate minus truth (e.g. a neighbour filter's position minus the true relative position).
    P : (..., d, d)
        The filter's covariance for that estimate: symmetric positive definite, or with a
        NaN entry where there is no estimate (that entry's NEES is NaN, and its ``err`` is
        not read).

    Returns
    -------
    (...) float64
        For a consistent filter its mean is ``d`` (chi-square with d degrees of freedom).
    """
    e = as_array("err", err, finite=False)
    P_ = as_array("P", P, finite=False)
    if e.ndim == 0:
        raise ValueError("err: must have shape (..., d), got ()")
    if P_.shape != (*e.shape, e.shape[-1]):
        raise ValueError(f"P: must have shape {(*e.shape, e.shape[-1])}, got {P_.shape}")
    # A covariance is symmetric positive definite; a NaN one (no estimate) gives NaN. Where
    # there is one, the error must be finite too (else the NEES would be NaN unannounced).
    ok = ~np.isnan(P_).any(axis=(-2, -1))
    inf = ok & ~np.isfinite(P_).all(axis=(-2, -1))
    if inf.any():  # only NaN means "no estimate"; an infinite covariance is no covariance
        where_p = tuple(int(k) for k in np.argwhere(inf)[0])
        raise ValueError(
            f"P: must be finite (or hold a NaN where there is no estimate), matrix {where_p} "
            "has an infinite entry"
        )
    e_bad = ok & ~np.isfinite(e).all(axis=-1)
    if e_bad.any():
        where_e = tuple(int(k) for k in np.argwhere(e_bad)[0])
        raise ValueError(
            f"err: must be finite where P is (NaN in both: no estimate), entry {where_e} is not"
        )
    # The project-wide bound on positions and velocities (an error of 1e300 had given NEES
    # inf; it keeps err^2 finite, though not every quadratic form with a tiny P).
    e_big = ok & ~(np.abs(e) <= MAGNITUDE_MAX).all(axis=-1)
    if e_big.any():
        where_e = tuple(int(k) for k in np.argwhere(e_big)[0])
        raise ValueError(f"err: must be at most 1e150 in magnitude, entry {where_e} is not")
    Pf = P_[ok]
    where = np.argwhere(ok)
    if Pf.size:
        scale = np.abs(Pf).max(axis=(-2, -1))
        asym = np.abs(Pf - np.swapaxes(Pf, -1, -2)).max(axis=(-2, -1))
        bad = np.flatnonzero(asym > 1e-9 * scale)
        if bad.size:
            raise ValueError(
                f"P: must be symmetric, matrix {tuple(int(k) for k in where[bad[0]])} is not"
            )
        low = np.linalg.eigvalsh(Pf)[..., 0]
        bad = np.flatnonzero(~(low > 0.0))
        if bad.size:
            raise ValueError(
                f"P: must be positive definite, matrix {tuple(int(k) for k in where[bad[0]])} has eigenvalue "
                f"{low[bad[0]]:.3g}"
            )
    out = np.full(e.shape[:-1], np.nan)
    x = np.linalg.solve(Pf, e[ok][..., None])[..., 0]
    out[ok] = np.einsum("...i,...i->...", e[ok], x)
    return out


def summary(metrics: dict[str, Any]) -> str:
    """Format a dict of per-world metric arrays as ``name: mean +- std`` lines."""
    lines = []
    for k, v in metrics.items():
        a = np.asarray(v, dtype=float)
        lines.append(f"{k:>22s}: {np.nanmean(a):9.3f} +- {np.nanstd(a):7.3f}")
    return "\n".join(lines)
