"""NEES/NIS-consistent tuning of the filters' diagonal Q and R with Ceres (sec. II-A).

The paper set Q and R of its Kalman filters "using the NEES metric ... to ensure
consistency of the state estimator". This module turns that into a tool: given Monte
Carlo runs of logged measurements (and, when available, the true states), it finds the
diagonal process noise Q (as a rate, eq:pred adds ``diag(q) dt``) and the measurement
noise R that make the filter statistically consistent. The filter runs inside the Ceres
cost in C++ (automatic differentiation through the very ``predict``/``correct`` the
neighbour bank uses), the parameters are log-variances (positive by construction), and
every Monte Carlo run is one residual block, so a robust loss acts per run. The solve
releases the GIL.

Two filter models are supported: the neighbour model (eq:model .. eq:pred, used by
:class:`swarmfly.NeighbourBank`) and the focal MRSE model (eq:focal_model, velocity
time constant ``tau`` and input ``v_d``).

Objective (details and the identifiability argument in ``docs/model/tuning.md``): per run
and step after the burn-in, the per-axis NEES as a deviance residual against its
chi-square(3) expectation (its squares are smallest where the *average* NEES is right);
the per-axis NIS summed over windows of updates, likewise against chi-square(window); and
the innovation autocorrelation at several lags (whiteness). NEES matching alone leaves a
family of "consistent but suboptimal" (Q, R) pairs; the NIS and whiteness terms remove it,
which is what makes R identifiable. Without ground truth (``mode="nis"``) only the last
two are used.

Examples
--------
>>> import swarmfly
>>> p = swarmfly.NoiseParams(process_noise=[0.01, 0.01, 0.1, 0.1, 1.0, 1.0])
>>> p.measurement_noise.shape
(3, 2)
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._validate import (
    INT32_MAX,
    MAGNITUDE_MAX,
    TIME_MAX,
    VARIANCE_MAX,
    as_array,
    as_int_array,
    as_variances,
    check_allocation,
    check_bool,
    check_gate_probability,
    check_int,
    check_required_keys,
    check_scalar,
    dataclass_from_dict,
)
from .filters import MeasurementLog, NeighbourFilterParams

__all__ = [
    "ConsistencyStats",
    "NoiseParams",
    "SolverSummary",
    "TuningKind",
    "TuningLog",
    "TuningOptions",
    "TuningResult",
    "chi2_interval",
    "evaluate_consistency",
    "simulate_linear_runs",
    "tune_focal_filter",
    "tune_neighbour_filter",
]


class TuningKind:
    """Row kinds of a :class:`TuningLog` (rows of eq:meas_matrix and of ``H^f``).

    Attributes
    ----------
    NONE : int
        -1: no measurement: predict only, NEES still evaluated
    POSITION : int
        0: h_p = 1
    VELOCITY : int
        1: h_v = 1 (neighbour model)
    ACCELERATION : int
        2: h_a = 1 (focal model)
    """

    NONE = -1
    POSITION = 0
    VELOCITY = 1
    ACCELERATION = 2


@dataclass
class NoiseParams:
    """The tuned quantities: diagonal Q (as a rate) and diagonal R (or R scales).

    Parameters
    ----------
    process_noise : array (6,)
        Diagonal of Q as a rate for ``[x, y, vx, vy, ax, ay]``; the prediction adds
        ``diag(process_noise) * dt`` (eq:pred). Entries > 0 and at most 1e30 (the
        filters' bound, as every entry below).
    measurement_noise : array (3, 2)
        Row k for measurement kind k (position, velocity, acceleration), columns x and y.
        With ``r_model="diagonal"`` these are the variances of ``R = diag(r_x, r_y)``;
        with ``r_model="scaled"`` they scale the covariance each row claims:
        ``R = D R_claimed D`` with ``D = diag(sqrt(r_x), sqrt(r_y))``. Entries > 0.
    initial_covariance : array (6,)
        Diagonal of P at the start of a run (its position block is replaced by the first
        measurement's R when the run starts from a measurement). Not tuned.
    """

    process_noise: NDArray[np.float64] = field(
        default_factory=lambda: np.array([0.01, 0.01, 0.1, 0.1, 2.0, 2.0])
    )
    measurement_noise: NDArray[np.float64] = field(default_factory=lambda: np.ones((3, 2)))
    initial_covariance: NDArray[np.float64] = field(
        default_factory=lambda: np.array([1.0, 1.0, 9.0, 9.0, 4.0, 4.0])
    )

    def __post_init__(self) -> None:
        # The filters' bound (VARIANCE_MAX): beyond it the runs' innovations overflow, and
        # evaluate_consistency returned NEES 1e-159 and NIS 0 for process_noise 1e160.
        self.process_noise = as_variances("process_noise", self.process_noise, positive=True)
        # The shape first: np.eye(2) (a covariance where variances belong) had been refused
        # as "entries must be > 0, got 0.0".
        r = as_array("measurement_noise", self.measurement_noise, finite=False)
        if r.shape not in ((3, 2), (2,)):
            raise ValueError(f"measurement_noise: must have shape (3, 2) or (2,), got {r.shape}")
        r = as_array(
            "measurement_noise", r, positive=True, hi=VARIANCE_MAX, why="a filter variance"
        )
        if r.shape == (2,):  # position only
            r = np.vstack([r, np.ones((2, 2))])
        self.measurement_noise = r
        self.initial_covariance = as_variances(
            "initial_covariance", self.initial_covariance, positive=True
        )

    @classmethod
    def from_filter_params(
        cls, params: NeighbourFilterParams, measurement_noise: ArrayLike | None = None
    ) -> NoiseParams:
        """Take Q and the initial covariance from a :class:`NeighbourFilterParams`.

        ``measurement_noise`` defaults to ones (with ``r_model="scaled"``: the claimed R).
        """
        if not isinstance(params, NeighbourFilterParams):
            raise ValueError(
                f"params: must be a NeighbourFilterParams, got {type(params).__name__}"
            )
        return cls(
            process_noise=params.process_noise,
            measurement_noise=np.ones((3, 2))
            if measurement_noise is None
            else as_array("measurement_noise", measurement_noise, finite=False),
            initial_covariance=params.initial_covariance,
        )

    def to_filter_params(self, base: NeighbourFilterParams | None = None) -> NeighbourFilterParams:
        """A :class:`NeighbourFilterParams` with this Q and initial covariance.

        Parameters
        ----------
        base : NeighbourFilterParams or None
            Where every other field (gate, timeout, ...) comes from; None: the defaults.
            R is not a filter parameter (each measurement brings its own).
        """
        base = base if base is not None else NeighbourFilterParams()
        if not isinstance(base, NeighbourFilterParams):
            raise ValueError(f"base: must be a NeighbourFilterParams, got {type(base).__name__}")
        return base.replace(
            process_noise=self.process_noise.copy(),
            initial_covariance=self.initial_covariance.copy(),
        )

    def replace(self, **changes: Any) -> NoiseParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def scaled(self, q: float = 1.0, r: float = 1.0) -> NoiseParams:
        """A copy with Q multiplied by ``q`` and R by ``r`` (a deliberately wrong start).

        ``q`` and ``r`` are finite and > 0 (every entry of Q and R stays > 0)."""
        qq = check_scalar("q", q, positive=True)
        rr = check_scalar("r", r, positive=True)
        return self.replace(
            process_noise=self.process_noise * qq, measurement_noise=self.measurement_noise * rr
        )


@dataclass
class TuningLog:
    """Monte Carlo runs of one filter, back to back (structure of arrays).

    Row i of a run: predict to ``t[i]`` (with input ``u[i]`` over the interval ending at
    ``t[i]`` for the focal model), then, unless ``kind[i]`` is ``TuningKind.NONE``,
    correct with ``z[i]``. NEES is evaluated after every row, NIS at every correction; the
    "average NEES at step k" averages row k of every run.

    Attributes
    ----------
    t : array (n,)
        Stamps [s], finite, non-decreasing inside a run.
    run : int array (n,)
        Run label of each row; the rows of one run must be contiguous.
    kind : int array (n,)
        :class:`TuningKind` of each row (-1 none, 0 position, 1 velocity, 2 acceleration).
    z : array (n, 2)
        Measurement (NaN allowed on ``NONE`` rows).
    R : array (n, 2, 2) or None
        Covariance each row claims (needed for ``r_model="scaled"``; identity if None).
    u : array (n, 2) or None
        Input ``v_d`` of the focal model.
    x0 : array (runs, 6) or None
        Initial state of each run. Without it every run must start with a position
        row, from which the track is created as :class:`swarmfly.NeighbourBank` does.
    offsets : int64 array (runs + 1,)
        Derived, not given: run i is rows ``offsets[i]:offsets[i + 1]``.
    """

    t: NDArray[np.float64]
    run: NDArray[np.int64]
    kind: NDArray[np.int8]
    z: NDArray[np.float64]
    R: NDArray[np.float64] | None = None
    u: NDArray[np.float64] | None = None
    x0: NDArray[np.float64] | None = None
    offsets: NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.t = as_array("t", self.t, (None,))
        n = self.t.shape[0]
        if n == 0:
            raise ValueError("logs: no runs (the log has no rows)")
        self.run = as_int_array("run", self.run, (n,))
        kind = as_int_array("kind", self.kind, (n,))
        if np.any((kind < -1) | (kind > 2)):
            bad = kind[(kind < -1) | (kind > 2)][0]
            raise ValueError(f"kind: must be -1, 0, 1 or 2, got {bad}")
        self.kind = kind.astype(np.int8)
        self.z = as_array("z", self.z, (n, 2), finite=False)
        meas = self.kind >= 0
        if not np.all(np.isfinite(self.z[meas])):
            i = int(np.flatnonzero(meas & ~np.all(np.isfinite(self.z), axis=1))[0])
            raise ValueError(f"z: row {i} is a measurement but z is {self.z[i].tolist()}")
        # The core's bound on positions: a z of 1e300 had given NEES and NIS inf.
        big = meas & ~np.all(np.abs(self.z) <= MAGNITUDE_MAX, axis=1)
        if np.any(big):
            i = int(np.flatnonzero(big)[0])
            raise ValueError(
                f"z: row {i} must be at most 1e150 in magnitude, got {self.z[i].tolist()}"
            )
        if self.R is None:
            self.R = np.broadcast_to(np.eye(2), (n, 2, 2)).copy()
        else:
            # A copy: the rows without a measurement are overwritten below (the caller's
            # array had been changed in place, and a read-only one refused by NumPy).
            R = as_array("R", self.R, (n, 2, 2), finite=False).copy()
            # Rows without a measurement may carry NaN; the rest is checked by the core
            # (a non-finite entry here, by row, as z's).
            R[~meas] = np.eye(2)
            bad = ~np.all(np.isfinite(R), axis=(1, 2))
            if np.any(bad):
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"R: row {i} is a measurement but R is {R[i].tolist()}")
            self.R = R
        if self.u is not None:
            self.u = as_array("u", self.u, (n, 2))
        starts = np.flatnonzero(np.r_[True, self.run[1:] != self.run[:-1]])
        labels = self.run[starts]
        if len(np.unique(labels)) != len(labels):
            raise ValueError("run: the rows of every run must be contiguous")
        self.offsets = np.r_[starts, n].astype(np.int64)
        if self.x0 is not None:
            self.x0 = as_array("x0", self.x0, (len(starts), 6))

    @property
    def n_runs(self) -> int:
        """Number of runs."""
        return len(self.offsets) - 1

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def _run_indices(self, runs: ArrayLike) -> NDArray[np.int64]:
        """Non-empty run indices in [0, n_runs), as int64 (the check of select and rows_of)."""
        idx = as_int_array("runs", runs, (None,))
        if idx.size == 0 or idx.min() < 0 or idx.max() >= self.n_runs:
            raise ValueError(f"runs: indices must lie in [0, {self.n_runs}), got {idx.tolist()}")
        return idx

    def select(self, runs: ArrayLike) -> TuningLog:
        """The sub-log of the given run indices.

        Parameters
        ----------
        runs : int array-like
            0-based positions of runs in this log (not their labels), each in
            ``[0, n_runs)``, at least one; the sub-log's runs are relabelled 0, 1, ...
        """
        idx = self._run_indices(runs)
        rows = np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in idx])
        return TuningLog(
            t=self.t[rows],
            run=np.repeat(np.arange(idx.size), np.diff(self.offsets)[idx]),
            kind=self.kind[rows],
            z=self.z[rows],
            R=None if self.R is None else self.R[rows],
            u=None if self.u is None else self.u[rows],
            x0=None if self.x0 is None else self.x0[idx],
        )

    def rows_of(self, runs: ArrayLike) -> NDArray[np.int64]:
        """Row indices of the given run indices (to select matching truth rows).

        Parameters
        ----------
        runs : int array-like
            As :meth:`select`: 0-based positions in ``[0, n_runs)``.
        """
        idx = self._run_indices(runs)
        return np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in idx])

    @classmethod
    def from_runs(cls, runs: Sequence[Mapping[str, Any] | MeasurementLog]) -> TuningLog:
        """Concatenate per-run logs (mappings with t, kind, z and optional R, u, x0, or
        :class:`swarmfly.MeasurementLog` objects of one track each)."""
        if not isinstance(runs, Sequence) or isinstance(runs, (str, bytes)):
            raise ValueError(
                f"logs: must be a sequence of runs (mappings or MeasurementLogs), got "
                f"{type(runs).__name__}"
            )
        if len(runs) == 0:
            raise ValueError("logs: no runs")
        cols: dict[str, list[Any]] = {k: [] for k in ("t", "kind", "z", "R", "u", "x0", "run")}
        for i, r in enumerate(runs):
            if isinstance(r, MeasurementLog):
                if len(np.unique(r.uav_id)) > 1:
                    raise ValueError(f"logs[{i}]: a run must track one UAV id")
                r = {"t": r.t, "kind": r.kind, "z": r.z, "R": r.R}
            if not isinstance(r, Mapping):
                raise ValueError(f"logs[{i}]: must be a mapping or a MeasurementLog")
            unknown = set(r) - {"t", "kind", "z", "R", "u", "x0"}
            if unknown:
                raise KeyError(f"logs[{i}]: unknown keys {sorted(unknown)}")
            for key in ("t", "kind", "z"):
                if key not in r:
                    raise KeyError(f"logs[{i}]: missing key {key!r}")
            t = as_array(f"logs[{i}].t", r["t"], (None,))
            m = t.shape[0]
            cols["t"].append(t)
            cols["run"].append(np.full(m, i))
            # Each run's arrays are converted here, so a bad one is named with its run;
            # finiteness (NaN allowed on rows without a measurement) is the log's check.
            cols["kind"].append(as_int_array(f"logs[{i}].kind", r["kind"], (m,)))
            for key, shape in (("z", (m, 2)), ("R", (m, 2, 2)), ("u", (m, 2)), ("x0", (6,))):
                v = r.get(key)
                cols[key].append(
                    None if v is None else as_array(f"logs[{i}].{key}", v, shape, finite=False)
                )
        out: dict[str, Any] = {"run": np.concatenate(cols["run"])}
        for key in ("t", "kind", "z"):
            out[key] = np.concatenate([np.asarray(v) for v in cols[key]])
        for key in ("R", "u", "x0"):
            vals = cols[key]
            if all(v is None for v in vals):
                out[key] = None
            elif any(v is None for v in vals):
                raise ValueError(f"logs: {key} given for some runs but not for others")
            elif key == "x0":
                out[key] = np.stack(vals)
            else:
                out[key] = np.concatenate(vals)
        return cls(**out)


@dataclass
class TuningOptions:
    """Objective and Ceres options of the tuner.

    Parameters
    ----------
    mode : {"nees", "nis"} or None
        ``"nees"`` with ground truth, ``"nis"`` without; None picks by whether truth is given.
    r_model : {"diagonal", "scaled"}
        How R of a row is formed from ``measurement_noise`` (see :class:`NoiseParams`).
    statistic : {"deviance", "log_ratio"}
        Residual of each chi-square statistic X with d degrees of freedom: the deviance
        ``sign(X/d - 1) sqrt(2 (X/d - log(X/d) - 1))``, whose squares are smallest where
        the arithmetic mean of X is d (the average-NEES criterion), or ``log X -
        E[log chi2(d)]``, smallest where the mean log matches (less sensitive to tails).
    burn_in : int
        First rows of every run left out of the objective and of the fractions.
    nis_window : int
        Per-axis NIS is summed over this many consecutive updates (chi-square(window)).
        With ``nis_weight > 0`` some stream (one measurement kind and axis of a run) must
        have that many updates after the burn-in, else ValueError naming ``nis_window``.
    whiteness_lags : int
        Lags of the innovation autocorrelation in the objective (0: none). A stream gives
        these terms only when it has at least ``4 whiteness_lags`` updates after the
        burn-in (shorter streams give none, silently).
    nees_weight, nis_weight, whiteness_weight : float
        Weights of the three residual groups (>= 0). NIS mode needs ``nis_weight > 0``:
        the whiteness terms do not depend on the scale of Q and R.
    loss : {"none", "huber", "cauchy", "soft_l1"}
        Robust loss applied to each run's residual block.
    loss_scale : float
        Its scale on a run's RMS standardized residual (about 1 for a consistent run).
    tune_process_noise : bool or bool array (6,)
        Which entries of Q are free.
    tune_measurement_noise : bool or bool array (3, 2)
        Which entries of ``measurement_noise`` are free (kinds absent from the data are
        always held fixed).
    max_iterations, function_tolerance, gradient_tolerance, parameter_tolerance
        Ceres Levenberg-Marquardt options.
    threads : int
        Ceres threads for the residual evaluation.
    probability : float
        Of the two-sided chi-square interval in the result (0.95).
    gate_probability : float or None
        Mahalanobis gate as ``NeighbourFilterParams.gate_probability`` (the bank's default
        is 0.9999): an update whose NIS exceeds the chi-square(2) quantile is not applied
        and contributes its expectation to the objective. None: no gate (the default; use
        the bank's value on data with outliers such as UVDAR false detections).
    timeout : float or None
        As ``NeighbourFilterParams.timeout``: a position row more than ``timeout`` seconds
        after the last applied position re-creates the track from itself (what the bank
        does after dropping a track); it contributes its expectation to the objective.
        None: never (the default).
    """

    mode: Literal["nees", "nis"] | None = None
    r_model: Literal["diagonal", "scaled"] = "diagonal"
    statistic: Literal["deviance", "log_ratio"] = "deviance"
    burn_in: int = 10
    nis_window: int = 4
    whiteness_lags: int = 10
    nees_weight: float = 1.0
    nis_weight: float = 1.0
    whiteness_weight: float = 1.0
    loss: Literal["none", "huber", "cauchy", "soft_l1"] = "none"
    loss_scale: float = 2.0
    tune_process_noise: Any = True
    tune_measurement_noise: Any = True
    max_iterations: int = 100
    function_tolerance: float = 1e-6
    gradient_tolerance: float = 1e-8
    parameter_tolerance: float = 1e-6
    threads: int = 1
    probability: float = 0.95
    gate_probability: float | None = None
    timeout: float | None = None

    def __post_init__(self) -> None:
        # (isinstance first: an array's `in` had raised NumPy's "truth value ... ambiguous")
        if not (self.mode is None or isinstance(self.mode, str)) or self.mode not in (
            None,
            "nees",
            "nis",
        ):
            raise ValueError(f"mode: must be 'nees', 'nis' or None, got {self.mode!r}")
        if not isinstance(self.r_model, str) or self.r_model not in ("diagonal", "scaled"):
            raise ValueError(f"r_model: must be 'diagonal' or 'scaled', got {self.r_model!r}")
        if not isinstance(self.statistic, str) or self.statistic not in ("deviance", "log_ratio"):
            raise ValueError(
                f"statistic: must be 'deviance' or 'log_ratio', got {self.statistic!r}"
            )
        if not isinstance(self.loss, str) or self.loss not in (
            "none",
            "huber",
            "cauchy",
            "soft_l1",
        ):
            raise ValueError(
                f"loss: must be 'none', 'huber', 'cauchy' or 'soft_l1', got {self.loss!r}"
            )
        self.burn_in = check_int("burn_in", self.burn_in, 0, INT32_MAX)
        self.nis_window = check_int("nis_window", self.nis_window, 1, INT32_MAX)
        self.whiteness_lags = check_int("whiteness_lags", self.whiteness_lags, 0, INT32_MAX)
        for name in ("nees_weight", "nis_weight", "whiteness_weight"):
            setattr(self, name, check_scalar(name, getattr(self, name), nonnegative=True))
        self.loss_scale = check_scalar("loss_scale", self.loss_scale, positive=True)
        self.tune_process_noise = self._mask("tune_process_noise", self.tune_process_noise, (6,))
        self.tune_measurement_noise = self._mask(
            "tune_measurement_noise", self.tune_measurement_noise, (3, 2)
        )
        self.max_iterations = check_int("max_iterations", self.max_iterations, 0, INT32_MAX)
        for name in ("function_tolerance", "gradient_tolerance", "parameter_tolerance"):
            setattr(self, name, check_scalar(name, getattr(self, name), nonnegative=True))
        self.threads = check_int("threads", self.threads, 1, INT32_MAX)
        self.probability = _probability(self.probability)
        if self.mode == "nis" and not self.nis_weight > 0:
            # the whiteness terms alone had let R collapse to 1e-8 of the truth
            raise ValueError(
                "nis_weight: NIS mode needs nis_weight > 0 (the whiteness terms alone leave "
                f"the scale of Q and R free), got {self.nis_weight!r}"
            )
        self.gate_probability = check_gate_probability("gate_probability", self.gate_probability)
        if self.timeout is not None:
            self.timeout = check_scalar("timeout", self.timeout, positive=True)

    @staticmethod
    def _mask(name: str, value: Any, shape: tuple[int, ...]) -> NDArray[np.bool_]:
        if isinstance(value, (bool, np.bool_)):
            return np.full(shape, bool(value))
        arr = np.asarray(value)
        if arr.dtype != bool or arr.shape != shape:
            raise ValueError(f"{name}: must be a bool or a bool array of shape {shape}")
        return arr.copy()

    def to_core(self, mode: str) -> _core.TuningOptions:
        """The C++ options struct."""
        self.__post_init__()  # re-check fields reassigned since construction
        o = _core.TuningOptions()
        o.mode = mode
        o.r_model = self.r_model
        o.statistic = self.statistic
        o.burn_in = self.burn_in
        o.nis_window = self.nis_window
        o.whiteness_lags = self.whiteness_lags
        o.nees_weight = self.nees_weight
        o.nis_weight = self.nis_weight
        o.whiteness_weight = self.whiteness_weight
        o.loss = self.loss
        o.loss_scale = self.loss_scale
        o.tune_q = [bool(b) for b in self.tune_process_noise]
        o.tune_r = [bool(b) for b in self.tune_measurement_noise.ravel()]
        o.max_iterations = self.max_iterations
        o.function_tolerance = self.function_tolerance
        o.gradient_tolerance = self.gradient_tolerance
        o.parameter_tolerance = self.parameter_tolerance
        o.num_threads = self.threads
        o.probability = self.probability
        o.gate_probability = 0.0 if self.gate_probability is None else self.gate_probability
        o.timeout = float("inf") if self.timeout is None else self.timeout
        o.validate()
        return o


@dataclass(frozen=True)
class ConsistencyStats:
    """Average NEES and NIS over runs at every step, with the chi-square interval.

    For step k with N runs, the average of N independent chi-square(d) variables lies in
    ``[chi2.ppf((1-p)/2, d N) / N, chi2.ppf((1+p)/2, d N) / N]`` with probability p when
    the filter is consistent; d = 6 for the NEES of the full state, 2 for the NIS.

    Attributes
    ----------
    nees : ndarray of float64
        (steps,) average NEES, NaN where no truth
    nees_count : ndarray of int64
        (steps,) runs contributing
    nees_lo : ndarray of float64
        (steps,) lower bound of the interval
    nees_hi : ndarray of float64
        (steps,) upper bound
    nis : ndarray of float64
        (steps,) average 2-D NIS, NaN where no update
    nis_count : ndarray of int64
        (steps,) runs with an applied update at the step
    nis_lo : ndarray of float64
        (steps,) lower bound of the NIS interval
    nis_hi : ndarray of float64
        (steps,) upper bound of the NIS interval
    nees_fraction_inside : float
        Fraction of steps >= burn_in inside the NEES interval
    nis_fraction_inside : float
        The same for the NIS, over the steps with an applied update (NaN if none)
    nees_mean : float
        Mean NEES over all rows >= burn_in (expectation 6)
    nis_mean : float
        Mean NIS over all applied updates >= burn_in (expectation 2); NaN, with a
        RuntimeWarning from :func:`evaluate_consistency` or the tuners, when every one was
        gated
    gated : int
        Updates rejected by the gate
    recreated : int
        Tracks re-created after the timeout
    """

    nees: NDArray[np.float64]
    nees_count: NDArray[np.int64]
    nees_lo: NDArray[np.float64]
    nees_hi: NDArray[np.float64]
    nis: NDArray[np.float64]
    nis_count: NDArray[np.int64]
    nis_lo: NDArray[np.float64]
    nis_hi: NDArray[np.float64]
    nees_fraction_inside: float
    nis_fraction_inside: float
    nees_mean: float
    nis_mean: float
    gated: int
    recreated: int

    @classmethod
    def _from(cls, d: Mapping[str, Any]) -> ConsistencyStats:
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls)})

    def __repr__(self) -> str:
        # The summary, not the per-step arrays (thousands of lines for a long log).
        return (
            f"ConsistencyStats(steps={self.nees.shape[0]}, nees_mean={self.nees_mean:.3g}, "
            f"nees_fraction_inside={self.nees_fraction_inside:.3g}, "
            f"nis_mean={self.nis_mean:.3g}, nis_fraction_inside={self.nis_fraction_inside:.3g}, "
            f"gated={self.gated}, recreated={self.recreated})"
        )


@dataclass(frozen=True)
class SolverSummary:
    """The Ceres summary as plain fields.

    Attributes
    ----------
    converged : bool
        Ceres terminated with CONVERGENCE
    usable : bool
        The solution is usable (converged or stopped at max_iterations)
    termination : str
        CONVERGENCE, NO_CONVERGENCE, FAILURE, ...
    message : str
        Ceres' message on termination.
    initial_cost : float
        Cost at the initial parameters.
    final_cost : float
        Cost at the solution.
    iterations : int
        Iterations run.
    successful_steps : int
        Accepted steps.
    unsuccessful_steps : int
        Rejected steps.
    num_residuals : int
        Residuals of the problem.
    num_parameters : int
        Free parameters
    num_threads_used : int
        Threads Ceres used.
    time_s : float
        Wall time of the solve [s].
    brief_report : str
        Ceres' one-line report.
    """

    converged: bool
    usable: bool
    termination: str
    message: str
    initial_cost: float
    final_cost: float
    iterations: int
    successful_steps: int
    unsuccessful_steps: int
    num_residuals: int
    num_parameters: int
    num_threads_used: int
    time_s: float
    brief_report: str


@dataclass(frozen=True)
class TuningResult:
    """What :func:`tune_neighbour_filter` found.

    ``converged`` is False when Ceres did not report convergence (e.g. it hit
    ``max_iterations``); ``summary.termination`` and ``summary.message`` say why.

    Attributes
    ----------
    params : NoiseParams
        The tuned parameters
    initial_params : NoiseParams
        The starting point given to the tuner.
    before : ConsistencyStats
        On the tuning data, with initial_params
    after : ConsistencyStats
        On the tuning data, with params
    summary : SolverSummary
        The Ceres summary of the solve.
    mode : str
        ``"nees"`` or ``"nis"``: the objective used.
    r_model : str
        ``"diagonal"`` or ``"scaled"``: how R was formed (see :class:`NoiseParams`).
    at_bounds : tuple of str
        The tuned entries (``"q_vx"``, ``"r_pos_y"``, ...) that ended on a bound of the
        search, ``exp(-25)`` or ``exp(15)``: the data did not pull them inside (often a
        variance the objective cannot see, such as q_x in NIS mode), so their value is the
        bound's, not an estimate. Marked in :meth:`table`.
    """

    params: NoiseParams
    initial_params: NoiseParams
    before: ConsistencyStats
    after: ConsistencyStats
    summary: SolverSummary
    mode: str
    r_model: str
    at_bounds: tuple[str, ...] = ()

    @property
    def converged(self) -> bool:
        """Whether the solve converged (see ``summary``)."""
        return self.summary.converged

    def table(self) -> str:
        """A before/after table as text."""
        rows = [
            ("mean NEES (expect 6)", self.before.nees_mean, self.after.nees_mean),
            (
                "NEES steps inside",
                self.before.nees_fraction_inside,
                self.after.nees_fraction_inside,
            ),
            ("mean NIS (expect 2)", self.before.nis_mean, self.after.nis_mean),
            ("NIS steps inside", self.before.nis_fraction_inside, self.after.nis_fraction_inside),
        ]
        for i, nm in enumerate(_Q_NAMES):
            rows.append((nm, self.initial_params.process_noise[i], self.params.process_noise[i]))
        for k, kn in enumerate(("pos", "vel", "acc")):
            for a, ax in enumerate("xy"):
                if (
                    self.initial_params.measurement_noise[k, a]
                    != self.params.measurement_noise[k, a]
                ):
                    rows.append(
                        (
                            f"r_{kn}_{ax}",
                            self.initial_params.measurement_noise[k, a],
                            self.params.measurement_noise[k, a],
                        )
                    )
        lines = [f"{'':24s} {'before':>12s} {'after':>12s}"]
        lines += [
            f"{n:24s} {b:12.5g} {a:12.5g}"
            + ("  (at a bound of the search)" * (n in self.at_bounds))
            for n, b, a in rows
        ]
        lines.append(f"solver: {self.summary.termination}, {self.summary.iterations} iterations")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"TuningResult(mode={self.mode!r}, converged={self.converged}, "
            f"NEES inside {self.before.nees_fraction_inside:.2f} -> "
            f"{self.after.nees_fraction_inside:.2f}, NIS inside "
            f"{self.before.nis_fraction_inside:.2f} -> {self.after.nis_fraction_inside:.2f}"
            + (f", at bounds: {', '.join(self.at_bounds)}" if self.at_bounds else "")
            + ")"
        )


def _probability(value: float) -> float:
    """An interval's probability: in (0, 1), at most 1 - 1e-15 (the chi-square quantile of 1
    is infinite; "must be <= 1, got 1.0" had said the opposite of the rule)."""
    p = check_scalar("probability", value)
    if not 0.0 < p <= 1.0 - 1e-15:
        raise ValueError(f"probability: must lie in (0, 1), at most 1 - 1e-15, got {value!r}")
    return p


def chi2_interval(probability: float, dof: float, n: int = 1) -> tuple[float, float]:
    """Two-sided interval of the mean of ``n`` chi-square(``dof``) variables.

    Parameters
    ----------
    probability : float
        Coverage, e.g. 0.95.
    dof : float
        Degrees of freedom of one variable (6 for the NEES of the neighbour state).
    n : int
        Number of averaged variables (runs).
    """
    p = _probability(probability)
    d = check_scalar("dof", dof, positive=True)
    m = check_int("n", n, 1, INT32_MAX)
    lo = _core.chi2_quantile(0.5 * (1 - p), d * m) / m
    hi = _core.chi2_quantile(0.5 * (1 + p), d * m) / m
    return float(lo), float(hi)


# ---- plumbing --------------------------------------------------------------------------


def _as_log(logs: Any) -> TuningLog:
    if isinstance(logs, TuningLog):
        return logs
    if isinstance(logs, MeasurementLog):
        return TuningLog.from_runs([logs])
    if isinstance(logs, Mapping):
        unknown = set(logs) - {"t", "run", "kind", "z", "R", "u", "x0"}
        if unknown:
            raise KeyError(f"logs: unknown keys {sorted(unknown)}")
        check_required_keys("logs", logs, TuningLog)
        return TuningLog(**logs)
    if isinstance(logs, Sequence) and not isinstance(logs, (str, bytes)):
        return TuningLog.from_runs(list(logs))
    raise ValueError(
        f"logs: must be a TuningLog, a mapping or a sequence of runs, got {type(logs).__name__}"
    )


def _as_truth(truth: Any, log: TuningLog) -> NDArray[np.float64] | None:
    if truth is None:
        return None
    if isinstance(truth, (str, bytes)) or not isinstance(truth, (Sequence, np.ndarray)):
        raise ValueError(
            f"truth: must be an (n, 6) array, a sequence of per-run (n_r, 6) arrays or None, "
            f"got {type(truth).__name__}"
        )
    if isinstance(truth, Sequence):
        if len(truth) != log.n_runs:
            raise ValueError(
                f"truth: {len(truth)} runs given for a log of {log.n_runs} runs (mismatched lengths)"
            )
        truth = np.concatenate([as_array(f"truth[{j}]", x, (None, 6)) for j, x in enumerate(truth)])
    arr = as_array("truth", truth)
    if arr.ndim != 2 or arr.shape[1] != 6 or arr.shape[0] != len(log):
        raise ValueError(
            f"truth: must have shape ({len(log)}, 6) (one true state per log row), got "
            f"{arr.shape} (mismatched lengths)"
        )
    return as_array("truth", arr, (len(log), 6), magnitude=True)  # 1e300 had given NEES inf


def _as_params(p: Any, name: str = "initial_params") -> NoiseParams:
    """``name``: the caller's argument (evaluate_consistency's is ``params``)."""
    if isinstance(p, NoiseParams):
        return p
    if isinstance(p, NeighbourFilterParams):
        return NoiseParams.from_filter_params(p)
    if isinstance(p, Mapping):
        return dataclass_from_dict(NoiseParams, p, name)
    raise ValueError(
        f"{name}: must be a NoiseParams, NeighbourFilterParams or mapping, got {type(p).__name__}"
    )


def _options(
    options: TuningOptions | Mapping[str, Any] | None, kw: dict[str, Any]
) -> TuningOptions:
    if options is None:
        base: dict[str, Any] = {}
    elif isinstance(options, TuningOptions):
        base = {f.name: getattr(options, f.name) for f in dataclasses.fields(TuningOptions)}
    elif isinstance(options, Mapping):
        base = dict(options)
    else:
        raise ValueError(f"options: must be a TuningOptions or a mapping, got {options!r}")
    base.update(kw)
    return dataclass_from_dict(TuningOptions, base, "")


def _core_args(
    log: TuningLog, truth: NDArray[np.float64] | None
) -> tuple[Any, Any, Any, Any, Any, Any, Any, Any]:
    return (log.offsets, log.t, log.kind, log.z, log.R, log.u, truth, log.x0)


def _tune(
    model: str,
    tau: float,
    logs: Any,
    truth: Any,
    initial_params: Any,
    options: TuningOptions | Mapping[str, Any] | None,
    kw: dict[str, Any],
    velocity_from_acceleration: bool = True,
) -> TuningResult:
    log = _as_log(logs)
    tr = _as_truth(truth, log)
    p = _as_params(initial_params)
    opt = _options(options, kw)
    mode = opt.mode or ("nees" if tr is not None else "nis")
    if mode == "nees" and tr is None:
        raise ValueError("truth: is required in NEES mode (pass mode='nis' for data without truth)")
    out = _core.tune_filter(
        model,
        tau,
        *_core_args(log, tr),
        p.process_noise,
        p.measurement_noise,
        p.initial_covariance,
        opt.to_core(mode),
        velocity_from_acceleration,
    )
    t = out["tuned"]
    before, after = ConsistencyStats._from(out["before"]), ConsistencyStats._from(out["after"])
    # One warning for the two (the gate rejects the same rows before and after, or nearly).
    _warn_without_nis(
        f"tune_{model}_filter",
        before if np.isnan(before.nis_mean) else after,
        opt.burn_in,
        opt.gate_probability,
        stacklevel=3,  # the user's call of tune_neighbour_filter / tune_focal_filter
    )
    tuned = NoiseParams(t["process_noise"], t["measurement_noise"], t["initial_covariance"])
    return TuningResult(
        params=tuned,
        initial_params=p,
        before=before,
        after=after,
        summary=SolverSummary(**out["summary"]),
        mode=mode,
        r_model=opt.r_model,
        at_bounds=_at_bounds(p, tuned, opt.to_core(mode)),
    )


_Q_NAMES = ("q_x", "q_y", "q_vx", "q_vy", "q_ax", "q_ay")


def _at_bounds(initial: NoiseParams, tuned: NoiseParams, core: Any) -> tuple[str, ...]:
    """The names of the entries the solve moved onto a bound of its log-variance search (a
    fixed entry keeps its initial value and is never listed)."""
    names = list(_Q_NAMES) + [f"r_{k}_{a}" for k in ("pos", "vel", "acc") for a in "xy"]
    before = np.concatenate([initial.process_noise, initial.measurement_noise.ravel()])
    after = np.concatenate([tuned.process_noise, tuned.measurement_noise.ravel()])
    log_after = np.log(after)
    hit = (after != before) & (
        (np.abs(log_after - core.log_lower) <= 1e-6) | (np.abs(log_after - core.log_upper) <= 1e-6)
    )
    return tuple(n for n, h in zip(names, hit) if h)


def tune_neighbour_filter(
    logs: TuningLog | Mapping[str, Any] | Sequence[Any],
    truth: ArrayLike | Sequence[ArrayLike] | None,
    initial_params: NoiseParams | NeighbourFilterParams | Mapping[str, Any],
    options: TuningOptions | Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> TuningResult:
    """Tune Q and R of the neighbour filter (eq:model .. eq:pred) for consistency.

    Parameters
    ----------
    logs : TuningLog, mapping, or sequence of per-run logs
        Monte Carlo runs of position (and velocity) measurements of one neighbour each.
    truth : array (n, 6), sequence of per-run (n_r, 6) arrays, or None
        True state at every row; None (or ``mode="nis"``) tunes on NIS and whiteness only.
    initial_params : NoiseParams, NeighbourFilterParams or mapping
        The starting point.
    options : TuningOptions or mapping, optional
        Objective and Ceres options; keyword arguments override single fields
        (e.g. ``max_iterations=50, threads=2``).

    Returns
    -------
    TuningResult
        Tuned parameters, average NEES/NIS before and after with the chi-square interval,
        the fraction of steps inside, and the Ceres summary. ``result.converged`` is False
        when the solve did not converge.

    Raises
    ------
    ValueError
        Data that cannot be tuned: no runs, mismatched lengths, NaN, truth missing in NEES
        mode, a run without a starting position and without ``x0``, bad options.
    KeyError
        Unknown option or log keys.

    Warns
    -----
    RuntimeWarning
        No update was applied after the burn-in, before or after tuning (every measurement
        gated): those NIS statistics are NaN.
    """
    return _tune("neighbour", 1.0, logs, truth, initial_params, options, kwargs)


def tune_focal_filter(
    logs: TuningLog | Mapping[str, Any] | Sequence[Any],
    truth: ArrayLike | Sequence[ArrayLike] | None,
    initial_params: NoiseParams | Mapping[str, Any],
    tau: float,
    options: TuningOptions | Mapping[str, Any] | None = None,
    *,
    velocity_from_acceleration: bool = True,
    **kwargs: Any,
) -> TuningResult:
    """Tune Q and R of the focal MRSE filter (eq:focal_model) for consistency.

    As :func:`tune_neighbour_filter`, with the focal model: ``e_d = exp(-dt/tau)`` on the
    velocity diagonal of A, ``B = 1 - e_d`` on the velocity rows, input ``logs.u`` (the
    desired velocity ``v_d``), position (kind 0) and acceleration (kind 2) rows.

    Parameters
    ----------
    logs : TuningLog, mapping or sequence of per-run logs
        The runs, with ``u`` (the input v_d) on every row; position (kind 0) and
        acceleration (kind 2) rows only.
    truth : array (n, 6), sequence of per-run arrays, or None
        True focal state per row ``[x, y, vx, vy, ax, ay]``; None: NIS mode.
    initial_params : NoiseParams or mapping
        The starting point (and the values of the entries held fixed).
    tau : float
        Velocity time constant of the focal model [s], > 0.
    options : TuningOptions, mapping or None
        As :func:`tune_neighbour_filter`; keyword arguments override its fields.
    velocity_from_acceleration : bool
        The A the filter to be tuned runs, as :class:`EnhancedMrseParams`
        ``velocity_from_acceleration``: True, the paper's A (``A[2,4] = A[3,5] = dt``);
        False, the consistent discretisation (those entries 0). Tune with the value the
        stack will fly: Q and R tuned for one A are not consistent for the other.

    Raises
    ------
    ValueError
        As :func:`tune_neighbour_filter`; a ``tau`` that is not finite and > 0, a
        ``velocity_from_acceleration`` that is not a bool (names it).
    """
    tau_v = check_scalar("tau", tau, positive=True)
    vfa = check_bool("velocity_from_acceleration", velocity_from_acceleration)
    return _tune("focal", tau_v, logs, truth, initial_params, options, kwargs, vfa)


def evaluate_consistency(
    logs: TuningLog | Mapping[str, Any] | Sequence[Any],
    truth: ArrayLike | Sequence[ArrayLike] | None,
    params: NoiseParams | NeighbourFilterParams | Mapping[str, Any],
    *,
    model: Literal["neighbour", "focal"] = "neighbour",
    tau: float = 1.0,
    r_model: Literal["diagonal", "scaled"] = "diagonal",
    burn_in: int = 10,
    probability: float = 0.95,
    gate_probability: float | None = None,
    timeout: float | None = None,
    velocity_from_acceleration: bool = True,
) -> ConsistencyStats:
    """Run the filter with ``params`` over the runs and return NEES/NIS statistics.

    Use it on held-out runs to check a tuning result. Each run is filtered by the model's
    equations (neighbour: eq:model_info, eq:pred, eq:meas_matrix, eq:corr1 .. eq:corr3;
    focal: eq:focal_model with H^f) with Q = ``diag(process_noise) dt`` and R from
    ``measurement_noise``; the NEES of the full state (6 dof) is evaluated after every
    row with truth, the 2-D NIS at every applied correction, and both are averaged over
    the runs at every step and compared with the chi-square interval of
    :func:`chi2_interval` (the NEES test of sec. II-A, "set using the NEES metric ... to
    ensure consistency").

    Parameters
    ----------
    logs : TuningLog, MeasurementLog, mapping, or sequence of per-run logs
        The Monte Carlo runs (see :class:`TuningLog`; a mapping takes its field names).
    truth : array (n, 6), sequence of per-run (n_r, 6) arrays, or None
        True state at every log row, finite; None: NIS statistics only (the NEES fields
        are NaN).
    params : NoiseParams, NeighbourFilterParams or mapping
        The Q, R and initial covariance to evaluate (a NeighbourFilterParams gives R =
        ones, see :meth:`NoiseParams.from_filter_params`).
    model : {"neighbour", "focal"}
        The filter model.
    tau : float
        Velocity time constant of the focal model [s], finite and > 0 (unused by the
        neighbour model).
    r_model : {"diagonal", "scaled"}
        How R of a row is formed from ``measurement_noise`` (see :class:`NoiseParams`).
    burn_in : int
        Rows of every run left out of the fractions and means, in [0, 2**31 - 1]; at least
        one row (with truth) or one measurement row (without) must remain after it.
    probability : float
        Coverage of the chi-square interval, in (0, 1).
    gate_probability : float or None
        Mahalanobis gate as ``NeighbourFilterParams.gate_probability``, in (0, 1); None:
        no gate.
    timeout : float or None
        As :class:`TuningOptions` ``timeout`` [s], > 0; None: tracks are never re-created.
    velocity_from_acceleration : bool
        The focal model's A, as :func:`tune_focal_filter` takes it (unused by the
        neighbour model).

    Returns
    -------
    ConsistencyStats
        Per-step average NEES / NIS (arrays of the longest run's length) with their
        intervals and counts, the fractions of steps >= ``burn_in`` inside, the means
        (expectations 6 and 2), and the gated and re-created counts.

    Raises
    ------
    ValueError
        A bad ``model``, ``r_model``, ``burn_in``, ``probability``, ``tau``,
        ``gate_probability``, ``timeout`` or ``velocity_from_acceleration`` (names it); ``params`` of another type (the
        message names ``initial_params``, the tuners' name for it); logs or truth that
        cannot be evaluated (no rows, mismatched lengths, NaN in a measurement; names
        ``logs``, ``truth`` or the log field); a burn-in that leaves nothing (names
        ``burn_in``).
    KeyError
        Unknown keys in a mapping ``logs`` or ``params``.

    Warns
    -----
    RuntimeWarning
        No update was applied after the burn-in (every measurement gated): the NIS
        statistics are NaN.

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> q, r = [0.01, 0.01, 0.1, 0.1, 1.0, 1.0], [0.25, 0.25]
    >>> log, truth = swarmfly.simulate_linear_runs(
    ...     q, r, n_runs=50, n_steps=40, rng=np.random.default_rng(0))
    >>> right = swarmfly.evaluate_consistency(
    ...     log, truth, swarmfly.NoiseParams(process_noise=q, measurement_noise=r))
    >>> bool(5.0 < right.nees_mean < 7.0)  # the true Q and R: mean NEES near 6
    True
    >>> wrong = swarmfly.evaluate_consistency(
    ...     log, truth, swarmfly.NoiseParams(process_noise=q, measurement_noise=[2.5, 2.5]))
    >>> bool(wrong.nis_mean < 1.0)  # R ten times too large: NIS far below 2
    True
    """
    if model not in ("neighbour", "focal"):
        raise ValueError(f"model: must be 'neighbour' or 'focal', got {model!r}")
    if r_model not in ("diagonal", "scaled"):
        raise ValueError(f"r_model: must be 'diagonal' or 'scaled', got {r_model!r}")
    log = _as_log(logs)
    tr = _as_truth(truth, log)
    p = _as_params(params, "params")
    b = check_int("burn_in", burn_in, 0, INT32_MAX)
    _check_after_burn_in(log, tr is not None, b)
    pr = _probability(probability)
    tau_v = check_scalar("tau", tau, positive=True)
    gate = check_gate_probability("gate_probability", gate_probability)
    tmo = float("inf") if timeout is None else check_scalar("timeout", timeout, positive=True)
    vfa = check_bool("velocity_from_acceleration", velocity_from_acceleration)
    out = _core.evaluate_filter(
        model,
        tau_v,
        *_core_args(log, tr),
        p.process_noise,
        p.measurement_noise,
        p.initial_covariance,
        r_model,
        b,
        pr,
        0.0 if gate is None else gate,
        tmo,
        vfa,
    )
    stats = ConsistencyStats._from(out)
    _warn_without_nis("evaluate_consistency", stats, b, gate, stacklevel=2)
    return stats


def _warn_without_nis(
    where: str, stats: ConsistencyStats, burn_in: int, gate: float | None, stacklevel: int
) -> None:
    """Say aloud that the NIS statistics are NaN: no update was applied after the burn-in
    (every measurement gated). NaN is the value for "no data"; silence would hide why.
    ``stacklevel`` counts from the caller of this helper (2: that caller's caller)."""
    if not np.isnan(stats.nis_mean):
        return
    warnings.warn(
        f"{where}: no measurement update was applied after the burn-in of {burn_in} rows "
        f"({stats.gated} gated in all), so the NIS statistics are NaN"
        + ("" if gate is None else f"; is gate_probability={gate} too small?"),
        RuntimeWarning,
        stacklevel=stacklevel + 1,
    )


def _check_after_burn_in(log: TuningLog, has_truth: bool, burn_in: int) -> None:
    """Refuse a burn-in that leaves nothing to evaluate (the tuner's check, made here).

    Step k of a run is its k-th row; statistics count from ``k >= burn_in``: NEES at
    every such row when there is truth, NIS at its measurement rows.
    """
    k = np.arange(len(log)) - np.repeat(log.offsets[:-1], np.diff(log.offsets))
    after = k >= burn_in
    if not has_truth:
        after &= log.kind >= 0
    if not np.any(after):
        raise ValueError(
            f"burn_in: no run has a step after the burn-in of {burn_in} rows: nothing to "
            f"evaluate (longest run: {int(np.diff(log.offsets).max())} rows)"
        )


def simulate_linear_runs(
    process_noise: ArrayLike,
    measurement_noise: ArrayLike,
    *,
    n_runs: int,
    n_steps: int,
    dt: float = 0.1,
    initial_covariance: ArrayLike = (1.0, 1.0, 9.0, 9.0, 4.0, 4.0),
    rng: np.random.Generator,
) -> tuple[TuningLog, NDArray[np.float64]]:
    """Gaussian Monte Carlo runs of exactly the neighbour filter's model (for testing).

    The true state follows eq:model (A of eq:model_info) with
    ``w ~ N(0, diag(process_noise) dt)`` and the position is measured every ``dt``
    (``h_p = 1`` of eq:meas_matrix) with ``v ~ N(0, diag(measurement_noise))``. The
    initial velocity and acceleration are drawn from ``initial_covariance`` (zero mean),
    the initial position uniformly in [-20, 20) m per axis; the first row measures it, so
    a filter with the true Q and R (and this initial covariance) is consistent from the
    first step.

    Parameters
    ----------
    process_noise : array (6,)
        Diagonal of Q as a rate for ``[x, y, vx, vy, ax, ay]``, finite and >= 0.
    measurement_noise : array (2,)
        Position measurement variances ``(r_x, r_y)`` [m^2], finite and > 0.
    n_runs, n_steps : int
        Runs and rows per run, integers in [1, 2**31 - 1]; the ``n_runs * n_steps`` rows
        (about 15 doubles each) must fit in the machine's physical memory.
    dt : float
        Time step [s], finite and > 0.
    initial_covariance : array (6,)
        Variances the initial state is drawn with (only the velocity and acceleration
        entries are used), finite and > 0.
    rng : numpy.random.Generator
        Source of randomness (required, for reproducible runs).

    Returns
    -------
    log : TuningLog
        ``n_runs * n_steps`` position rows (kind 0) at ``t = 0, dt, ...``, run labels
        ``0..n_runs-1``, R = ``diag(measurement_noise)``.
    truth : ndarray (n_runs * n_steps, 6)
        The true state at every row.

    Raises
    ------
    ValueError
        ``rng`` is not a Generator (names ``rng``), or a wrong shape, sign or non-finite
        value (names ``process_noise``, ``measurement_noise``, ``initial_covariance``,
        ``n_runs``, ``n_steps`` or ``dt``); a variance above the filters' 1e30 or a last
        stamp ``dt (n_steps - 1)`` above their 1e10 s (names it); a simulation too large
        for memory (names ``n_steps``).

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> log, truth = swarmfly.simulate_linear_runs(
    ...     [0.01] * 6, [0.25, 0.25], n_runs=3, n_steps=5, rng=np.random.default_rng(1))
    >>> len(log), log.n_runs, truth.shape
    (15, 3, (15, 6))
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"rng: must be a numpy.random.Generator (np.random.default_rng(seed)), got "
            f"{type(rng).__name__}"
        )
    # The filters' bounds (VARIANCE_MAX, TIME_MAX): the log must be one they can run.
    q = as_variances("process_noise", process_noise)
    r = as_array("measurement_noise", measurement_noise, (2,), positive=True, hi=VARIANCE_MAX)
    p0 = as_variances("initial_covariance", initial_covariance, positive=True)
    nr = check_int("n_runs", n_runs, 1, INT32_MAX)
    ns = check_int("n_steps", n_steps, 1, INT32_MAX)
    # truth (n, 6), z (n, 2), R (n, 2, 2), t, run, kind: about 15 doubles per row.
    check_allocation("n_steps", nr * ns * 15 * 8, f"{nr} x {ns} simulated rows")
    h = check_scalar("dt", dt, positive=True)
    if h * (ns - 1) > TIME_MAX:
        raise ValueError(
            f"dt: the last stamp, dt x (n_steps - 1) = {h * (ns - 1):g} s, must be at most "
            f"the filters' 1e10 s, got dt = {dt!r}"
        )
    x = np.zeros((nr, 6))
    x[:, 2:] = rng.standard_normal((nr, 4)) * np.sqrt(p0[2:])
    x[:, :2] = rng.uniform(-20, 20, (nr, 2))
    truth = np.empty((nr, ns, 6))
    for k in range(ns):
        if k > 0:
            x[:, 0:2] += h * x[:, 2:4] + 0.5 * h * h * x[:, 4:6]
            x[:, 2:4] += h * x[:, 4:6]
            x += rng.standard_normal((nr, 6)) * np.sqrt(q * h)
        truth[:, k] = x
    z = truth[:, :, :2] + rng.standard_normal((nr, ns, 2)) * np.sqrt(r)
    log = TuningLog(
        t=np.tile(np.arange(ns) * h, nr),
        run=np.repeat(np.arange(nr), ns),
        kind=np.zeros(nr * ns, dtype=np.int8),
        z=z.reshape(-1, 2),
        R=np.broadcast_to(np.diag(r), (nr * ns, 2, 2)).copy(),
    )
    return log, truth.reshape(-1, 6)
