"""Helpers shared by the simulation modules: validation of config fields and geometry."""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import INT32_MAX, check_bool, check_int, check_scalar

__all__ = [
    "OWN_CHECK",
    "SEED_MAX",
    "check_bool",
    "check_choice",
    "check_pair",
    "check_range",
    "check_seed",
    "check_table_types",
    "check_unique",
    "check_unique_seeds",
    "libm_atan2",
    "libm_direction",
    "libm_exp",
    "pair_search",
    "wrap_angle",
]

#: Largest run seed: the log stores it as an ``int64`` (:meth:`swarmfly.sim.SimLog.save`).
SEED_MAX = 2**63 - 1

#: Dataclass field metadata key: the field's ``__post_init__`` checks its type and range
#: itself, :func:`check_table_types` skips it (``field(metadata={OWN_CHECK: True})``).
OWN_CHECK = "swarmfly_own_check"


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of the strings ``choices``, else raise ValueError."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}: must be one of {list(choices)}, got {value!r}")
    return value


def check_pair(name: str, value: Any, max_norm: float | None = None) -> tuple[float, float]:
    """Return a finite 2-vector given as a list/tuple of two numbers (of length at most
    ``max_norm`` when given)."""
    # (ndim only of an array: np.ndim of a ragged list raises NumPy's own words)
    if (
        not isinstance(value, (list, tuple, np.ndarray))
        or (isinstance(value, np.ndarray) and value.ndim != 1)
        or len(value) != 2
    ):
        raise ValueError(f"{name}: must be a list of two numbers, got {value!r}")
    out = (check_scalar(f"{name}[0]", value[0]), check_scalar(f"{name}[1]", value[1]))
    if max_norm is not None and math.hypot(*out) > max_norm:
        raise ValueError(f"{name}: must be at most {max_norm:g} m from the origin, got {value!r}")
    return out


def check_range(name: str, value: Any) -> float:
    """Return a detection or radio range [m]: a real number > 0, ``inf`` allowed (no limit)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{name}: must be a real number, got {value!r}")
    v = float(value)
    if not v > 0:  # NaN fails too
        raise ValueError(f"{name}: must be > 0 (inf: unlimited), got {value!r}")
    return v


def check_positive_int(name: str, value: Any, minimum: int = 1, maximum: int = INT32_MAX) -> int:
    """Return an integer in ``[minimum, maximum]`` (default maximum: a C++ int's); a float,
    even a whole one, is refused (a count written ``3.0`` is a typo in a scenario)."""
    if isinstance(value, (float, np.floating)):
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    return check_int(name, value, minimum, maximum)


def check_seed(name: str, value: Any) -> int:
    """Return a run seed: an integer (Python or NumPy, not bool) in ``[0, SEED_MAX]``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: must be an integer >= 0, got {value!r}")
    v = int(value)
    if not 0 <= v <= SEED_MAX:
        raise ValueError(f"{name}: must be an integer in [0, 2**63 - 1], got {value!r}")
    return v


def check_unique(name: str, values: list[Any], what: str = "value") -> list[Any]:
    """Return ``values`` when none repeats (by ``==``; arrays compared whole): a repeated
    seed or grid value is the same run twice, which would count double in a sweep's means.
    Raises ValueError naming ``name``: ``"<name>: <what> <v> given twice"``. Hashable values
    are checked through a set, so 100 000 seeds cost one pass."""
    seen: set[Any] = set()
    unhashable: list[Any] = []
    for v in values:
        try:
            repeated = v in seen
            seen.add(v)
        except TypeError:  # lists, arrays: compared with the earlier unhashable ones
            repeated = any(_same(v, w) for w in unhashable)
            unhashable.append(v)
        if repeated:
            raise ValueError(f"{name}: {what} {v!r} given twice")
    return values


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except ValueError:  # NumPy arrays compare elementwise
        return bool(np.array_equal(a, b))


def check_unique_seeds(name: str, seeds: list[int]) -> list[int]:
    """:func:`check_unique` for seeds (``"<name>: seed <s> given twice"``)."""
    return check_unique(name, seeds, "seed")


def _hint_kinds(hint: Any) -> set[Any]:
    return {hint, *typing.get_args(hint)}


def check_table_types(cls: type, data: Mapping[str, Any], where: str = "") -> None:
    """Check the numbers of a table meant for dataclass ``cls`` against its field types.

    The one type rule of configuration tables, applied to every key (nested tables
    recursively) before the dataclasses' own range checks: a ``bool`` (TOML ``true``) is
    not a number, so it is refused for a ``float`` or ``int`` field; an ``int`` field
    takes integers in ``[-INT32_MAX - 1, INT32_MAX]`` (it becomes a C++ ``int``). Errors are
    ValueErrors naming the dotted key; unknown keys are left to
    :func:`swarmfly._validate.dataclass_from_dict`. A field whose metadata has
    ``OWN_CHECK`` (the run seed, :func:`check_seed`: up to ``2**63 - 1``, it never becomes a
    C++ ``int``) is left to its dataclass's own check, so that it has one rule and one
    message everywhere.
    """
    if not (dataclasses.is_dataclass(cls) and isinstance(data, Mapping)):
        return
    hints = typing.get_type_hints(cls)
    own = {f.name for f in dataclasses.fields(cls) if f.metadata.get(OWN_CHECK)}
    for key, val in data.items():
        if not isinstance(key, str) or key not in hints or key in own:
            continue
        path = f"{where}.{key}" if where else key
        hint = hints[key]
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            check_table_types(hint, val, path)
            continue
        kinds = _hint_kinds(hint)
        if bool in kinds or not kinds & {int, float}:
            continue
        if isinstance(val, (bool, np.bool_)):
            what = "a real number" if float in kinds else "an integer"
            raise ValueError(f"{path}: must be {what}, got {val!r}")
        if (
            int in kinds
            and float not in kinds
            and isinstance(val, (int, np.integer))
            and not -INT32_MAX - 1 <= int(val) <= INT32_MAX
        ):
            # The C++ int the value goes to; the field's own (narrower) bounds follow. The
            # range itself had read as if a negative n_worlds were allowed.
            bound = "at most 2**31 - 1" if int(val) > 0 else "at least -2**31"
            raise ValueError(f"{path}: must be an integer {bound} (a C++ int), got {val!r}")


def _elementwise(f: Callable[..., float], nin: int) -> Callable[..., NDArray[np.float64]]:
    u = np.frompyfunc(f, nin, 1)

    def g(*args: Any) -> NDArray[np.float64]:
        return np.asarray(u(*args), dtype=np.float64)

    g.__name__ = g.__qualname__ = f"libm_{f.__name__}"
    g.__doc__ = (
        f"``math.{f.__name__}`` elementwise over arrays (broadcast as a ufunc): the C "
        "library's function, on every CPU, as the C++ core calls it."
    )
    return g


# The world's transcendental functions go through the C library (Python's math), not NumPy's
# ufuncs: on a CPU with AVX-512, np.exp, np.sin, np.cos and np.arctan2 run NumPy's own vector
# kernels, whose last bits differ from the C library's (numpy/numpy#23523), so one seed would
# fly differently, bit for bit, on another kind of CPU (a sweep on a mixed cluster would not
# give one table). They are called on B x N values at the start and on B per substep (the
# target), where the cost of a Python call per value is small.
libm_exp = _elementwise(math.exp, 1)
libm_atan2 = _elementwise(math.atan2, 2)
_cos = np.frompyfunc(math.cos, 1, 1)
_sin = np.frompyfunc(math.sin, 1, 1)


def libm_direction(a: ArrayLike) -> NDArray[np.float64]:
    """The unit vectors ``[cos a, sin a]`` (shape ``a.shape + (2,)``), by ``math.cos`` and
    ``math.sin`` elementwise: the C library's functions, as :func:`libm_exp`."""
    return np.stack([_cos(a), _sin(a)], axis=-1).astype(np.float64)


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
