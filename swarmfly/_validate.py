"""Input validation shared by the whole package.

Every check raises :class:`ValueError` (or :class:`KeyError` for unknown names) whose
message starts with the argument's name and shows the offending value, so a user sees
what to fix instead of a crash, a silent NaN or a pybind11 ``TypeError``.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "as_array",
    "as_covariances",
    "as_int_array",
    "check_scalar",
    "dataclass_from_dict",
]

T = TypeVar("T")


def _shape_str(shape: Sequence[int | None]) -> str:
    return (
        "("
        + ", ".join("n" if s is None else str(s) for s in shape)
        + ("," if len(shape) == 1 else "")
        + ")"
    )


def _first_bad(a: NDArray[Any]) -> str:
    idx = np.argwhere(~np.isfinite(a))[0]
    return f"{a[tuple(idx)]!r} at index {tuple(int(i) for i in idx)}"


def as_array(
    name: str,
    value: ArrayLike,
    shape: Sequence[int | None] | None = None,
    *,
    finite: bool = True,
    nonnegative: bool = False,
    positive: bool = False,
) -> NDArray[np.float64]:
    """Convert ``value`` to a C-contiguous float64 array and check it.

    ``shape`` may use ``None`` for a free dimension. Raises ValueError naming ``name``.
    """
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an array ({exc})") from None
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating)
        or np.issubdtype(arr.dtype, np.integer)
        or arr.dtype == bool
    ):
        raise ValueError(f"{name}: must be a real numeric array, got dtype {arr.dtype}")
    arr = np.asarray(arr, dtype=np.float64, order="C")
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape))
        if not ok:
            raise ValueError(f"{name}: must have shape {_shape_str(shape)}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite, got {_first_bad(arr)}")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name}: entries must be > 0, got {arr[arr <= 0].flat[0]!r}")
    if nonnegative and np.any(arr < 0):
        raise ValueError(f"{name}: entries must be >= 0, got {arr[arr < 0].flat[0]!r}")
    return arr


def as_int_array(
    name: str, value: ArrayLike, shape: Sequence[int | None] | None = None
) -> NDArray[np.int64]:
    """Convert ``value`` to a C-contiguous int64 array; floats must be whole numbers."""
    arr = np.asarray(value)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise ValueError(f"{name}: must be an integer array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.floating):
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError(f"{name}: must hold whole numbers")
    out = np.asarray(arr, dtype=np.int64, order="C")
    if shape is not None:
        ok = out.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, out.shape))
        if not ok:
            raise ValueError(f"{name}: must have shape {_shape_str(shape)}, got {out.shape}")
    return out


def as_covariances(name: str, value: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    """Check a stack of 2x2 (or one 2x2) symmetric positive-definite covariances.

    Returns an ``(n, 2, 2)`` array (or ``(2, 2)`` for a single matrix).
    """
    arr = as_array(name, value)
    single = arr.ndim == 2
    stack = arr[None] if single else arr
    if stack.ndim != 3 or stack.shape[1:] != (2, 2) or (n is not None and stack.shape[0] != n):
        want = "(2, 2)" if n is None else f"({n}, 2, 2)"
        raise ValueError(f"{name}: must have shape {want}, got {arr.shape}")
    scale = np.maximum(1.0, np.abs(stack).max(axis=(1, 2)))
    asym = np.abs(stack[:, 0, 1] - stack[:, 1, 0]) > 1e-9 * scale
    if np.any(asym):
        i = int(np.argmax(asym))
        raise ValueError(f"{name}: must be symmetric, matrix {i} is {stack[i].tolist()}")
    det = stack[:, 0, 0] * stack[:, 1, 1] - stack[:, 0, 1] * stack[:, 1, 0]
    bad = (stack[:, 0, 0] <= 0) | (det <= 0)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: must be positive definite, matrix {i} is {stack[i].tolist()}")
    return arr


def check_scalar(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    lo: float | None = None,
    hi: float | None = None,
    integer: bool = False,
) -> float:
    """Check a real scalar; returns it as float (or int when ``integer``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if integer and v != int(v):
        raise ValueError(f"{name}: must be a whole number, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"{name}: must be > 0, got {value!r}")
    if nonnegative and not v >= 0:
        raise ValueError(f"{name}: must be >= 0, got {value!r}")
    if lo is not None and v < lo:
        raise ValueError(f"{name}: must be >= {lo}, got {value!r}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be <= {hi}, got {value!r}")
    return int(v) if integer else v


def dataclass_from_dict(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from a mapping (e.g. a TOML table).

    Unknown keys raise KeyError naming the key and the known ones; nested dataclass
    fields are built recursively; the dataclass's own ``__post_init__`` validates values.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    if not isinstance(data, Mapping):
        raise ValueError(f"{where or cls.__name__}: must be a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for key, val in data.items():
        path = f"{where}.{key}" if where else key
        if key not in fields:
            raise KeyError(f"{path}: unknown key; known keys are {sorted(fields)}")
        hint = hints.get(key)
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            val = dataclass_from_dict(hint, val, path)
        kwargs[key] = val
    try:
        return cls(**kwargs)
    except ValueError as exc:
        msg = str(exc)
        if not where or msg.startswith((where + ".", where + ":")):
            raise  # the message already names the full key
        raise ValueError(f"{where}: {msg}") from None
