"""Helpers shared by the simulation modules: validation of config fields and geometry."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import check_scalar

__all__ = ["check_bool", "check_choice", "check_pair", "pair_search", "wrap_angle"]


def check_bool(name: str, value: Any) -> bool:
    """Return ``value`` if it is a real bool (TOML ``true``/``false``), else raise ValueError."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: must be true or false, got {value!r}")
    return bool(value)


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of the strings ``choices``, else raise ValueError."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}: must be one of {list(choices)}, got {value!r}")
    return value


def check_pair(name: str, value: Any) -> tuple[float, float]:
    """Return a finite 2-vector given as a list/tuple of two numbers."""
    if not isinstance(value, (list, tuple, np.ndarray)) or len(value) != 2:
        raise ValueError(f"{name}: must be a list of two numbers, got {value!r}")
    return (check_scalar(f"{name}[0]", value[0]), check_scalar(f"{name}[1]", value[1]))


def check_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """Return a whole number >= ``minimum``."""
    if isinstance(value, float) or isinstance(value, bool):
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    v = check_scalar(name, value, integer=True, lo=minimum)
    return int(v)


def wrap_angle(a: NDArray[np.float64] | float) -> Any:
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


# Below this many candidate pairs per step the dense all-pairs test is faster than a tree.
_DENSE_LIMIT = 64


def pair_search(
    p: NDArray[np.float64], radius: float
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """All ordered pairs ``(w, i, j)``, ``i != j``, with ``|p[w, j] - p[w, i]| <= radius``.

    Parameters
    ----------
    p : (B, N, 2) float64
        Positions of N agents in each of B worlds.
    radius : float
        Search radius [m] (``inf`` gives all pairs).

    Returns
    -------
    w, i, j : (P,) intp
        World, first and second agent of each pair, sorted by ``(w, i, j)``. Dense
        ``O(N^2)`` test for small N, a k-d tree (``O(N log N)``, all worlds in one tree,
        placed side by side) otherwise, so that memory and time grow with the number
        of pairs, not with ``N^2``.
    """
    B, N, _ = p.shape
    if N <= _DENSE_LIMIT or not math.isfinite(radius):
        d = p[:, None, :, :] - p[:, :, None, :]  # d[w, i, j] = p_j - p_i
        d2 = d[..., 0] ** 2 + d[..., 1] ** 2
        mask = d2 <= radius * radius
        idx = np.arange(N)
        mask[:, idx, idx] = False
        w, i, j = np.nonzero(mask)
        return w, i, j
    from scipy.spatial import cKDTree

    lo = p.min(axis=(0, 1))
    span = float((p.max(axis=(0, 1)) - lo).max())
    shift = span + 4.0 * radius + 1.0
    flat = (p - lo).copy()
    flat[:, :, 0] += (np.arange(B) * shift)[:, None]
    tree = cKDTree(flat.reshape(-1, 2))
    pr = tree.query_pairs(radius, output_type="ndarray")
    a = np.concatenate([pr[:, 0], pr[:, 1]])
    b = np.concatenate([pr[:, 1], pr[:, 0]])
    order = np.argsort(a * (B * N) + b, kind="stable")
    a, b = a[order], b[order]
    w = a // N
    return w, a - w * N, b - w * N
