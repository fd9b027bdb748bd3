"""The shared input checks of swarmfly._validate: exact integer ranges (before any cast to
a narrower type), strict bools, and the memory bound on outputs sized by an argument."""

from __future__ import annotations

import numpy as np
import pytest

from swarmfly import _validate
from swarmfly._validate import (
    INT32_MAX,
    as_int_array,
    check_allocation,
    check_bool,
    check_int,
    check_scalar,
)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (2**31, r"^n: must be an integer in \[1, 2147483647\], got 2147483648$"),
        (0, r"^n: must be an integer in \[1, 2147483647\], got 0$"),
        (10**400, r"^n: must be an integer in \[1, 2147483647\]"),  # beyond float: no OverflowError
        (2.5, r"^n: must be a whole number, got 2.5$"),
        (float("nan"), r"^n: must be a whole number"),
        (float("inf"), r"^n: must be a whole number"),
        (True, r"^n: must be an integer, got True$"),
        (np.True_, r"^n: must be an integer"),
        ("3", r"^n: must be an integer, got '3'$"),
        (None, r"^n: must be an integer, got None$"),
    ],
)
def test_check_int_rejects(value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        check_int("n", value, 1, INT32_MAX)


def test_check_int_is_exact_and_accepts_whole_floats() -> None:
    assert check_int("n", 2**63 - 1) == 2**63 - 1  # no float rounding (2**63 - 1 is not a float)
    assert type(check_int("n", np.int16(7), 1, 9)) is int
    assert check_int("n", 3.0, 1, 9) == 3
    assert check_int("n", INT32_MAX, 1, INT32_MAX) == INT32_MAX
    # check_scalar(integer=True) goes through it: exact, and sign bounds on the integer.
    assert check_scalar("n", 2**62 + 1, integer=True) == 2**62 + 1
    with pytest.raises(ValueError, match=r"^n: must be >= 0, got -1$"):
        check_scalar("n", -1, integer=True, nonnegative=True)
    with pytest.raises(ValueError, match=r"^x: must be finite, got 1000"):
        check_scalar("x", 10**400)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ([1e30], r"^ids: out of int64 range, got 1e\+30$"),
        ([0.0, -1e19], r"^ids: out of int64 range, got -1e\+19$"),
        ([2.0**63], r"^ids: out of int64 range, got 9.223372036854776e\+18$"),
        (np.array([2**63], np.uint64), r"^ids: out of int64 range, got 9223372036854775808$"),
        ([1, 2**70], r"^ids: out of int64 range, got 1180591620717411303424 at index \(1,\)$"),
        ([1.5], r"^ids: must hold whole numbers, got 1.5$"),
        ([np.nan], r"^ids: must hold whole numbers, got nan$"),
        ([True], r"^ids: must be an integer array, got dtype bool$"),
        ([None], r"^ids: must be an integer array, got dtype object$"),
        ([[1], [1, 2]], r"^ids: cannot be read as an integer array"),
    ],
)
def test_as_int_array_rejects_instead_of_wrapping(value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        as_int_array("ids", value)


def test_as_int_array_checks_the_range_of_a_narrower_target_before_the_cast() -> None:
    with pytest.raises(ValueError, match=r"^c: must lie in \[0, 200\] \(C_f\), got 4294967301 at"):
        as_int_array("c", [3, 2**32 + 5], lo=0, hi=200, why=" (C_f)")
    with pytest.raises(ValueError, match=r"^c: must lie in \[0, 200\], got -1.0 at index \(0,\)$"):
        as_int_array("c", [-1.0], lo=0, hi=200)
    out = as_int_array("c", np.array([0, 200], np.uint8), lo=0, hi=200)
    assert out.dtype == np.int64 and out.tolist() == [0, 200]
    # Extremes of int64 survive exactly (as ints and as the exact float -2**63).
    assert as_int_array("c", [2**63 - 1, -(2**63)]).tolist() == [2**63 - 1, -(2**63)]
    assert as_int_array("c", -(2.0**63)).tolist() == -(2**63)


@pytest.mark.parametrize("value", ["False", "", 0, 1, 1.0, None, [True], np.array(True)])
def test_check_bool_rejects_everything_but_bools(value: object) -> None:
    with pytest.raises(ValueError, match=r"^flag: must be a bool, got "):
        check_bool("flag", value)


def test_check_bool_accepts_python_and_numpy_bools() -> None:
    assert check_bool("flag", np.False_) is False
    assert check_bool("flag", True) is True


def test_check_allocation_bounds_by_physical_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    limit = _validate._physical_memory()
    assert limit > 2**26  # a real figure (this machine has more than 64 MiB)
    check_allocation("steps", limit, "the output")
    with pytest.raises(ValueError, match=r"^steps: the output would take .* GiB, more than"):
        check_allocation("steps", limit + 1, "the output")
    monkeypatch.setattr(_validate, "_physical_memory", lambda: 1000)
    with pytest.raises(ValueError, match=r"^n_steps: rows would take"):
        check_allocation("n_steps", 1001, "rows")
