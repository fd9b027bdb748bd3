"""Input validation shared by the whole package.

Every check raises :class:`ValueError` (or :class:`KeyError` for unknown names) whose
message starts with the argument's name and shows the offending value, so a user sees
what to fix instead of a crash, a silent NaN or a pybind11 ``TypeError``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "INT32_MAX",
    "INT64_MAX",
    "INT64_MIN",
    "as_array",
    "as_covariance",
    "as_covariances",
    "as_int_array",
    "check_allocation",
    "check_bool",
    "check_int",
    "check_scalar",
    "dataclass_from_dict",
    "first_index",
]

#: Largest value of a C++ ``int`` (counts, sizes, thread numbers passed to the core).
INT32_MAX = 2**31 - 1
#: Range of a C++ ``std::int64_t`` (ids, and every integer array before a narrower cast).
INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
#: Largest magnitude of a position, velocity or acceleration (the core's ``kMaxMagnitude``):
#: beyond it a squared norm overflows a double and geometry built on it silently breaks.
MAGNITUDE_MAX = 1e150
#: Largest entry of a filter's noise or initial-covariance diagonal (the core's
#: ``kMaxVariance``): with stamps up to :data:`TIME_MAX` a prediction's position variance
#: stays near 1e80 or below, far from overflowing the innovation's determinant.
VARIANCE_MAX = 1e30
#: Largest standard deviation a parameter may claim (the core's ``kMaxSigma``): its
#: square, a variance, is at most :data:`VARIANCE_MAX`.
SIGMA_MAX = 1e15
#: Largest time stamp of the filters and the stack [s] (the core's ``kMaxTime``; 317 years,
#: so Unix time in seconds fits): beyond it one prediction's dt^5 overflows the variances.
TIME_MAX = 1e10

T = TypeVar("T")


def limit_str(x: float) -> str:
    """A bound as the messages and the core write it: 1e30, 1e10, 300, 2.5 (not 1e+30 or
    1000000000000000.0)."""
    return f"{x:g}".replace("e+", "e")


def _shape_str(shape: Sequence[int | None]) -> str:
    return (
        "("
        + ", ".join("n" if s is None else str(s) for s in shape)
        + ("," if len(shape) == 1 else "")
        + ")"
    )


def _first_bad(a: NDArray[Any]) -> str:
    i = first_index(~np.isfinite(a))
    return f"{a[i]!r} at index {i}"


def as_array(
    name: str,
    value: ArrayLike,
    shape: Sequence[int | None] | None = None,
    *,
    finite: bool = True,
    nonnegative: bool = False,
    positive: bool = False,
    magnitude: bool = False,
    hi: float | None = None,
    why: str = "",
) -> NDArray[np.float64]:
    """Convert ``value`` to a C-contiguous float64 array and check it.

    ``shape`` may use ``None`` for a free dimension. ``magnitude=True`` also bounds every
    entry by :data:`MAGNITUDE_MAX` (positions, velocities: the core's bound); ``hi`` bounds
    every entry from above (``why``, if given, is the reason the message gives). Raises
    ValueError naming ``name``.
    """
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an array ({exc})") from None
    # Not bool: True is no position or variance (check_scalar refuses a scalar True alike),
    # and a mask passed where numbers belong is a mistake to name, not a 0/1 array to use.
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise ValueError(f"{name}: must be a real numeric array, got dtype {arr.dtype}")
    _check_shape(name, arr, shape)  # before the float64 copy
    arr = np.asarray(arr, dtype=np.float64, order="C")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite, got {_first_bad(arr)}")
    if magnitude and not np.all(np.abs(arr) <= MAGNITUDE_MAX):
        i = first_index(~(np.abs(arr) <= MAGNITUDE_MAX))
        raise ValueError(
            f"{name}: must be finite and at most 1e150 in magnitude (a squared norm overflows "
            f"beyond), got {arr[i]!r} at index {i}"
        )
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name}: entries must be > 0, got {arr[arr <= 0].flat[0]!r}")
    if nonnegative and np.any(arr < 0):
        raise ValueError(f"{name}: entries must be >= 0, got {arr[arr < 0].flat[0]!r}")
    if hi is not None and np.any(arr > hi):
        i = first_index(arr > hi)
        raise ValueError(
            f"{name}: entries must be at most {limit_str(hi)}{f' ({why})' if why else ''}, "
            f"got {arr[i]!r} at index {i}"
        )
    return arr


def as_variances(name: str, value: Any, positive: bool = False) -> NDArray[np.float64]:
    """Check a filter's (6,) noise or initial-covariance diagonal: finite, >= 0 (> 0 with
    ``positive``) and at most :data:`VARIANCE_MAX`. Raises ValueError naming ``name``."""
    return as_array(
        name,
        value,
        (6,),
        nonnegative=not positive,
        positive=positive,
        hi=VARIANCE_MAX,
        why="a prediction's variance would overflow its innovation's determinant",
    )


def check_time(name: str, t: Any) -> float:
    """Check a time stamp of a filter or the stack: finite, >= 0 and at most
    :data:`TIME_MAX` [s]. Raises ValueError naming ``name``."""
    v = check_scalar(name, t, nonnegative=True)
    if v > TIME_MAX:
        raise ValueError(
            f"{name}: must be at most 1e10 s (a prediction over a longer interval overflows "
            f"the covariance), got {t!r}"
        )
    return v


def check_sigma(name: str, value: Any, *, positive: bool = True) -> float:
    """Check a claimed standard deviation: finite, > 0 (>= 0 without ``positive``) and at
    most :data:`SIGMA_MAX`, its square being a filter variance (the core's ``check_sigma``)."""
    return check_scalar(
        name,
        value,
        positive=positive,
        nonnegative=not positive,
        hi=SIGMA_MAX,
        why="its square is a variance, <= 1e30",
    )


def check_period(name: str, value: Any) -> float:
    """Check a period or interval [s] a filter predicts over: finite, > 0 and at most
    :data:`TIME_MAX` (the core's ``check_period``)."""
    return check_scalar(
        name, value, positive=True, hi=TIME_MAX, unit="s", why="the filters' time bound"
    )


def as_times(name: str, value: Any) -> NDArray[np.float64]:
    """Check a (n,) array of time stamps as :func:`check_time` checks one."""
    return as_array(
        name,
        value,
        (None,),
        nonnegative=True,
        hi=TIME_MAX,
        why="a prediction over a longer interval overflows the covariance",
    )


def _index(flat: int, shape: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(int(k) for k in np.unravel_index(flat, shape))


def first_index(mask: NDArray[np.bool_]) -> tuple[int, ...]:
    """Index (as plain ints) of the first true entry of ``mask``, for error messages."""
    return tuple(int(k) for k in np.argwhere(mask)[0])


def _check_shape(name: str, arr: NDArray[Any], shape: Sequence[int | None] | None) -> None:
    """Raise ValueError naming ``name`` unless ``arr`` has ``shape`` (None: any size). The
    converters call it before any copy or value test: a wrong-shaped broadcast view of 1e9
    rows had raised MemoryError instead of naming its shape."""
    if shape is None:
        return
    ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape))
    if not ok:
        raise ValueError(f"{name}: must have shape {_shape_str(shape)}, got {arr.shape}")


def _range_str(lo: int, hi: int) -> str:
    return f"[{lo}, {hi}]"


def as_bool_array(
    name: str, value: ArrayLike, shape: Sequence[int | None] | None = None
) -> NDArray[np.bool_]:
    """Convert ``value`` to a C-contiguous bool array: bools, or integers that are all 0 or 1
    (a float 0.3 is not a truth value, so floats are refused rather than cast). A ragged
    list, a wrong dtype or shape raises ValueError naming ``name``."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists: NumPy's message had not named the argument
        raise ValueError(f"{name}: cannot be read as a bool array ({exc})") from None
    if arr.dtype != np.bool_ and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name}: must be a bool array (or of 0 and 1), got dtype {arr.dtype}")
    _check_shape(name, arr, shape)  # before the 0 / 1 test, which allocates a full-size mask
    if arr.dtype != np.bool_ and not np.all((arr == 0) | (arr == 1)):
        raise ValueError(f"{name}: must be a bool array (or of 0 and 1), got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.bool_)


def as_int_array(
    name: str,
    value: ArrayLike,
    shape: Sequence[int | None] | None = None,
    *,
    lo: int = INT64_MIN,
    hi: int = INT64_MAX,
    why: str = "",
) -> NDArray[np.int64]:
    """Convert ``value`` to a C-contiguous int64 array whose entries lie in ``[lo, hi]``.

    Integer arrays (any width, signed or not, or Python ints of any size) and float arrays
    of whole numbers are accepted; bools and everything else are not. Every range check
    runs on the exact values BEFORE any cast, so an out-of-range entry (a float like 1e30,
    a uint64 above 2**63 - 1, a Python int beyond int64) raises instead of wrapping, and a
    caller that narrows the result (e.g. to int32) passes ``hi`` so that it cannot wrap
    either. ``why`` (e.g. ``" (C_f = max_features)"``) explains a bound in the message.
    """
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an integer array ({exc})") from None
    if arr.dtype == object:
        # Python ints beyond int64 (NumPy keeps them as objects): name the first such entry.
        flat = arr.ravel()
        if flat.size and all(
            isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in flat
        ):
            for i, v in enumerate(flat):
                if not INT64_MIN <= int(v) <= INT64_MAX:
                    where = "" if arr.ndim == 0 else f" at index {_index(i, arr.shape)}"
                    raise ValueError(f"{name}: out of int64 range, got {int(v)}{where}")
        raise ValueError(f"{name}: must be an integer array, got dtype {arr.dtype}")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"{name}: must be an integer array, got dtype {arr.dtype}")
    _check_shape(name, arr, shape)  # before the value checks and the copy
    if np.issubdtype(arr.dtype, np.floating):
        bad = ~np.isfinite(arr) | (arr != np.round(arr))
        if np.any(bad):
            at = first_index(bad)
            raise ValueError(f"{name}: must hold whole numbers, got {float(arr[at])!r}")
        # float64(2**63) is the first float above INT64_MAX; -2**63 is exact.
        out_of_range = (arr < -(2.0**63)) | (arr >= 2.0**63)
        if np.any(out_of_range):
            at = first_index(out_of_range)
            raise ValueError(f"{name}: out of int64 range, got {float(arr[at])!r}")
    elif arr.dtype.kind == "u" and arr.size and int(arr.max()) > INT64_MAX:
        raise ValueError(f"{name}: out of int64 range, got {int(arr.max())}")
    out = np.asarray(arr, dtype=np.int64, order="C")
    if (lo > INT64_MIN or hi < INT64_MAX) and out.size:
        bad = (out < lo) | (out > hi)
        if np.any(bad):
            at = first_index(bad)
            where = "" if out.ndim == 0 else f" at index {at}"
            raise ValueError(
                f"{name}: must lie in {_range_str(lo, hi)}{why}, got {_orig(arr, at)}{where}"
            )
    return out


def _orig(arr: NDArray[Any], i: tuple[int, ...]) -> str:
    v = arr[i]
    return repr(float(v)) if np.issubdtype(arr.dtype, np.floating) else str(int(v))


def check_int(
    name: str, value: Any, lo: int = INT64_MIN, hi: int = INT64_MAX, *, why: str = ""
) -> int:
    """Check an integer scalar in ``[lo, hi]`` and return it as a Python int.

    Accepts Python and NumPy integers and floats holding a whole number (TOML and JSON
    readers may give ``3.0``); rejects bools, strings, NaN and everything else. The range
    is checked on the exact value, before any conversion, so a value too large for the
    C++ type it is going to (``INT32_MAX`` for an ``int``) raises a ValueError naming
    ``name`` and the allowed range instead of a pybind11 ``TypeError`` or a wrap-around.
    """
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        v = int(value)
    elif isinstance(value, (float, np.floating)):
        f = float(value)
        if not math.isfinite(f) or f != math.floor(f):
            raise ValueError(f"{name}: must be a whole number, got {value!r}")
        v = int(f)
    else:
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    if not lo <= v <= hi:
        raise ValueError(f"{name}: must be an integer in {_range_str(lo, hi)}{why}, got {value!r}")
    return v


def check_bool(name: str, value: Any) -> bool:
    """Check a boolean flag: only ``bool`` and ``numpy.bool_`` are accepted.

    ``bool(value)`` would turn any object into a flag (``bool("False")`` is True), so the
    strings, numbers and ``None`` a user or a config file may pass raise ValueError.
    """
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: must be a bool, got {value!r}")
    return bool(value)


def _physical_memory() -> int:
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):  # not POSIX: assume a 16 GiB machine
        return 16 * 2**30


def check_allocation(name: str, n_bytes: int, what: str) -> None:
    """Refuse an output of ``n_bytes`` that could not fit in this machine's memory.

    The bound is the machine's physical memory (``os.sysconf``): an array larger than
    that can only end in a MemoryError after minutes of swapping or in the OOM killer.
    ``name`` is the argument that sets the size, ``what`` describes the output.
    """
    limit = _physical_memory()
    if n_bytes > limit:
        raise ValueError(
            f"{name}: {what} would take {n_bytes / 2**30:.3g} GiB, more than this machine's "
            f"physical memory ({limit / 2**30:.3g} GiB)"
        )


def det2_kept(c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Determinants of the less definite of the two symmetric matrices that the triangles
    of each 2x2 matrix of ``c`` (..., 2, 2) give, ``a d - max(b^2, c^2)`` (the core's
    ``det2_kept``): within the symmetry tolerance a covariance then passes whichever
    triangle the filters keep; for ``b == c`` it is the determinant, bit for bit."""
    off = np.maximum(c[..., 0, 1] * c[..., 0, 1], c[..., 1, 0] * c[..., 1, 0])
    return c[..., 0, 0] * c[..., 1, 1] - off


def spd2_fault(stack: NDArray[np.float64]) -> tuple[int, str] | None:
    """The first matrix of a finite (k, 2, 2) stack that is not a covariance, and what it
    fails ("symmetric", judged first over the whole stack, or "positive definite"), or
    None: the core's check_covariance2. Symmetric to 1e-9 of each matrix's own largest
    entry (with a floor at 1, [[1e-10, 4e-10], [-4e-10, 1e-10]] had passed, and the
    triangle the core keeps made it indefinite), definite by :func:`det2_kept`."""
    scale = np.abs(stack).max(axis=(1, 2))
    asym = np.abs(stack[:, 0, 1] - stack[:, 1, 0]) > 1e-9 * scale
    if np.any(asym):
        return int(np.argmax(asym)), "symmetric"
    # a normal determinant, as the core's: a subnormal one inverts to inf
    bad = (stack[:, 0, 0] <= 0) | (det2_kept(stack) < np.finfo(np.float64).tiny)
    if np.any(bad):
        return int(np.argmax(bad)), "positive definite"
    return None


def as_covariances(name: str, value: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    """Check a stack of 2x2 (or one 2x2) symmetric positive-definite covariances.

    Returns an ``(n, 2, 2)`` array (or ``(2, 2)`` for a single matrix). Entries are bounded
    by :data:`MAGNITUDE_MAX` as positions are (beyond it the determinant overflows, and the
    positive-definite test would be decided by an inf or a NaN).
    """
    # The shape before as_array's float64 copy (a wrong-shaped broadcast view is no memory).
    try:
        shp = np.shape(value)
    except Exception:  # ragged: as_array names it
        shp = None
    if shp is not None:
        st = (1, *shp) if len(shp) == 2 else shp  # as `stack` below
        if len(st) != 3 or st[1:] != (2, 2) or (n is not None and st[0] != n):
            want = "(2, 2)" if n is None else f"({n}, 2, 2)"
            raise ValueError(f"{name}: must have shape {want}, got {shp}")
    arr = as_array(name, value, magnitude=True)  # a ragged value: as_array names it
    single = arr.ndim == 2
    stack = arr[None] if single else arr
    fault = spd2_fault(stack)
    if fault is not None:
        i, what = fault
        raise ValueError(f"{name}: must be {what}, matrix {i} is {stack[i].tolist()}")
    return arr


def as_psd_covariances(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    """Check a stack of ``n`` 2x2 symmetric positive SEMI-definite covariances (a position
    known exactly has a zero one); returns an ``(n, 2, 2)`` array.

    The tolerances are the core's (``check_obs`` in ``cpp/src/flocking.cpp``): symmetric to
    1e-9 relative, non-negative diagonal, determinant >= -1e-12 scale^2 with ``scale =
    max |entry|``; entries bounded by :data:`MAGNITUDE_MAX`. The ValueError names
    ``name`` and the first bad row.
    """
    c = as_array(name, value, (n, 2, 2), magnitude=True)
    if n == 0:
        return c
    scale = np.abs(c).max(axis=(1, 2))
    det = det2_kept(c)
    bad = (
        (np.abs(c[:, 0, 1] - c[:, 1, 0]) > 1e-9 * scale)
        | (c[:, 0, 0] < 0)
        | (c[:, 1, 1] < 0)
        | (det < -1e-12 * scale**2)
    )
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(
            f"{name}: must be symmetric positive semi-definite, row {i} is {c[i].tolist()}"
        )
    return c


def as_covariance(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Check ONE 2x2 symmetric positive-definite covariance; returns a (2, 2) array.

    Unlike :func:`as_covariances` without ``n``, a (1, 2, 2) or (0, 2, 2) stack is refused:
    a single measurement's covariance must be exactly (2, 2).
    """
    arr = as_array(name, value, (2, 2))
    return as_covariances(name, arr)


def check_scalar(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    lo: float | None = None,
    hi: float | None = None,
    integer: bool = False,
    allow_inf: bool = False,
    why: str = "",
    unit: str = "",
) -> float:
    """Check a real scalar; returns it as float (or int when ``integer``).

    With ``integer`` the value goes through :func:`check_int` (exact, int64 range), and
    the sign and ``lo``/``hi`` bounds are checked on the exact integer. With ``allow_inf``
    +inf passes the finiteness test (a parameter whose inf means "no bound"); the sign and
    bounds still apply, and NaN and -inf are still refused. ``why``, if given, is the
    reason a bound's message gives (as the core's ``check_at_most``), ``unit`` the unit
    written after the bound ("1e10 s").
    """
    v: float
    if integer:
        v = check_int(name, value)
    elif isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be a real number, got {value!r}")
    else:
        try:
            v = float(value)
        except OverflowError:  # a Python int beyond the float range
            raise ValueError(f"{name}: must be finite, got {value!r}") from None
        if not math.isfinite(v) and not (allow_inf and v == math.inf):
            raise ValueError(f"{name}: must be finite, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"{name}: must be > 0, got {value!r}")
    if nonnegative and not v >= 0:
        raise ValueError(f"{name}: must be >= 0, got {value!r}")
    reason = (f" {unit}" if unit else "") + (f" ({why})" if why else "")
    if lo is not None and v < lo:
        raise ValueError(f"{name}: must be >= {limit_str(lo)}{reason}, got {value!r}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be <= {limit_str(hi)}{reason}, got {value!r}")
    return v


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
        # "kp: must be >= 0" from the dataclass's own check reads "stack.flocking.kp: ...":
        # the full key, as a TOML user would write it.
        head = msg.partition(":")[0]
        if head.partition("[")[0].partition(".")[0] in fields:
            raise ValueError(f"{where}.{msg}") from None
        raise ValueError(f"{where}: {msg}") from None


P = TypeVar("P")


class BuiltFromParams(typing.Generic[P]):
    """Base of the objects a core object is built in from a parameter dataclass.

    The core object takes the parameters once, when it is built, so the Python object keeps
    its own copy of them: ``params`` returns a copy of that, and changing the dataclass given
    to the constructor (or the copy ``params`` returns) changes nothing. Before, both were
    the same object as the caller's, changes to them were silently ignored, and ``repr``
    showed the ignored values. To fly other parameters, build a new object, e.g. with
    ``dataclasses.replace(obj.params, kp=0.6)``.
    """

    _params: P

    def _take_params(self, params: P | None, cls: type[P], article: str = "a") -> P:
        """Check ``params`` (None: the defaults), keep a deep copy and return it."""
        import copy

        p = cls() if params is None else params
        if not isinstance(p, cls):
            raise ValueError(f"params: must be {article} {cls.__name__}, got {type(p).__name__}")
        self._params = copy.deepcopy(p)
        return self._params

    @property
    def params(self) -> P:
        """A copy of the parameters this object was built with (changing it changes
        nothing: build a new object, e.g. with ``dataclasses.replace(obj.params, ...)``)."""
        import copy

        return copy.deepcopy(self._params)


def check_required_keys(name: str, data: Mapping[str, Any], cls: type) -> None:
    """KeyError naming ``name`` and the first field of dataclass ``cls`` without a default
    that ``data`` lacks (``cls(**data)`` would raise a TypeError naming ``__init__``)."""
    for f in dataclasses.fields(cls):
        no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if f.init and no_default and f.name not in data:
            raise KeyError(f"{name}: missing key {f.name!r}")


#: The field metadata that gives how a ``None`` value is written to TOML, which has no
#: null: ``field(default=..., metadata={TOML_NONE: value})``. Without it a None is left out
#: of the file and reads back as the default (a gate turned off had come back on).
TOML_NONE = "toml_none"


def gate_probability_field(default: float | None = 0.9999) -> Any:
    """The dataclass field of a filter's ``gate_probability``: ``None`` (no gate) is written
    to TOML as 1, the same gate (:func:`check_gate_probability`)."""
    return dataclasses.field(default=default, metadata={TOML_NONE: 1.0})


def check_gate_probability(name: str, value: Any) -> float | None:
    """A Mahalanobis gate's probability: in (0, 1), or ``None`` or 1 for no gate (returned
    as None). 1 is the same gate as None: its chi-square quantile is infinite, so every
    update passes; it is how a scenario file (TOML, no null) writes "off"."""
    if value is None:
        return None
    v = check_scalar(name, value)
    if v == 1.0:
        return None
    if not 0.0 < v < 1.0:
        raise ValueError(
            f"{name}: must lie in (0, 1], or be None (1 and None: no gate), got {value!r}"
        )
    return v
