"""The focal UAV's own state estimate: the Enhanced MRSE and its adaptive fusion with VIO.

* :class:`EnhancedMrse` -- the focal-UAV linear Kalman filter of eq:focal_model (state
  ``[x, y, vx, vy, ax, ay]`` in frame L, input ``u = v_d`` through a first-order velocity
  response with ``e_d = exp(-dt / tau)``), corrected by the unsynchronized measurements of
  H^f: the self-position x^U derived from mutual perception
  (:func:`self_position_from_neighbours`) and the IMU's lateral acceleration.
* :class:`AdaptiveFusion` -- eq:lambdat (lambda_e from the VIO feature count and ages),
  eq:lambda (lambda follows lambda_e at rate q) and eq:fusion (fused p, v, a).
* :class:`VelocityMrse` -- the earlier, velocity-only MRSE (horyna2022estimation) behind
  the same interface: the Table IV baseline.

Every class holds the state of one agent. Stamps are absolute times [s] and must not
decrease; each update first predicts the filter to its stamp.

Examples
--------
>>> import numpy as np, swarmfly
>>> f = swarmfly.EnhancedMrse(swarmfly.EnhancedMrseParams(tau=0.5))
>>> f.predict(0.1, v_d=[5.0, 0.0])
>>> f.update_position(0.1, z=[0.05, 0.0], R=np.eye(2) * 0.04).status.name
'APPLIED'
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._validate import (
    INT32_MAX,
    MAGNITUDE_MAX,
    BuiltFromParams,
    as_array,
    as_bool_array,
    as_covariance,
    as_covariances,
    as_int_array,
    as_psd_covariances,
    as_times,
    as_variances,
    check_bool,
    check_gate_probability,
    check_int,
    check_scalar,
    check_time,
    gate_probability_field,
)

__all__ = [
    "AdaptiveFusion",
    "AdaptiveFusionParams",
    "DerivedMeasurement",
    "EnhancedMrse",
    "EnhancedMrseParams",
    "FusedState",
    "FusionResult",
    "MrseEventKind",
    "MrseEventLog",
    "MrseReplayResult",
    "MrseStatus",
    "MrseUpdate",
    "VelocityMrse",
    "VelocityMrseParams",
    "fuse_replay",
    "lambda_estimate",
    "lambda_step",
    "replay_mrse",
    "self_position_from_neighbours",
]

Array = NDArray[np.float64]


class MrseStatus(enum.IntEnum):
    """What an MRSE update did.

    Attributes
    ----------
    APPLIED : int
        0: predicted to the stamp and corrected (eq:corr1 .. eq:corr3)
    GATED : int
        1: NIS beyond the Mahalanobis gate: rejected
    SKIPPED : int
        2: nothing to apply (no usable neighbour; an input row, or a neighbour row before the
        last of its group, in a replay)
    """

    APPLIED = 0
    GATED = 1
    SKIPPED = 2


class MrseUpdate(NamedTuple):
    """Outcome of one update: its :class:`MrseStatus` and NIS (NaN if not computed).

    Attributes
    ----------
    status : MrseStatus
        What the filter did with the measurement.
    nis : float
        Normalised innovation squared (2 dof); NaN if not computed.
    """

    status: MrseStatus
    nis: float


class DerivedMeasurement(NamedTuple):
    """A pseudo-measurement combined from several neighbours.

    Attributes
    ----------
    z : ndarray of float64
        (2,) the estimate
    R : ndarray of float64
        (2, 2) its covariance
    used : int
        Neighbours combined
    """

    z: Array
    R: Array
    used: int


@dataclass
class EnhancedMrseParams:
    """Parameters of :class:`EnhancedMrse` (eq:focal_model).

    Parameters
    ----------
    tau : float
        Time constant [s] of the first-order velocity response: ``e_d = exp(-dt / tau)``.
        It should match the UAV's velocity controller (the simulation's ``tau``).
    velocity_from_acceleration : bool
        ``True`` (default): A[2, 4] = A[3, 5] = dt exactly as eq:focal_model writes A.
        That A counts a commanded acceleration twice (through e_d and through the
        acceleration state), so on a true first-order response the velocity lags the
        truth during manoeuvres; ``False`` zeroes those entries, the consistent
        discretisation of a first-order response (see docs/model.md for measured NEES).
    process_noise : array (6,)
        Diagonal of Q as a rate for ``[x, y, vx, vy, ax, ay]``; the prediction adds
        ``diag(process_noise) * dt``. Entries >= 0 and at most 1e30 (time stamps are at
        most 1e10 s: beyond either a prediction overflows the covariance).
    initial_covariance : array (6,)
        Diagonal of P at the start (the UAV starts at the origin of its frame L, at rest).
        Entries > 0 and at most 1e30.
    gate_probability : float or None
        Mahalanobis gate on the self-position updates (chi-square, 2 dof). ``None`` or 1:
        off (a scenario file writes 1: TOML has no null).
    """

    tau: float = 0.5
    velocity_from_acceleration: bool = True
    process_noise: Array = field(
        default_factory=lambda: np.array([0.01, 0.01, 0.05, 0.05, 1.0, 1.0])
    )
    initial_covariance: Array = field(
        default_factory=lambda: np.array([0.01, 0.01, 0.01, 0.01, 0.1, 0.1])
    )
    gate_probability: float | None = gate_probability_field()

    def __post_init__(self) -> None:
        self.tau = check_scalar("tau", self.tau, positive=True)
        self.velocity_from_acceleration = check_bool(
            "velocity_from_acceleration", self.velocity_from_acceleration
        )
        self.process_noise = as_variances("process_noise", self.process_noise)
        self.initial_covariance = as_variances(
            "initial_covariance", self.initial_covariance, positive=True
        )
        self.gate_probability = check_gate_probability("gate_probability", self.gate_probability)

    def to_core(self) -> _core.EnhancedMrseParams:
        """The C++ options struct (validated once more on the C++ side)."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.EnhancedMrseParams()
        p.tau = self.tau
        p.velocity_from_acceleration = self.velocity_from_acceleration
        p.process_noise = self.process_noise
        p.initial_covariance = self.initial_covariance
        p.gate_probability = self.gate_probability
        p.validate()
        return p

    def replace(self, **changes: Any) -> EnhancedMrseParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass
class VelocityMrseParams:
    """Parameters of :class:`VelocityMrse` (the velocity-only MRSE baseline).

    Parameters
    ----------
    process_noise : array (6,)
        Diagonal of Q as a rate of the constant-acceleration model (eq:model_info);
        entries >= 0 and at most 1e30, as :class:`EnhancedMrseParams`.
    initial_covariance : array (6,)
        Diagonal of P at the start; entries > 0 and at most 1e30.
    baseline : float
        Shortest span [s] between the two relative positions of one neighbour that are
        differenced into its relative velocity.
    max_baseline : float
        A neighbour's anchor older than this [s] is discarded (>= ``baseline``).
    gate_probability : float or None
        Mahalanobis gate on the self-velocity updates. ``None`` or 1: off.
    """

    process_noise: Array = field(default_factory=lambda: np.array([0.0, 0.0, 0.05, 0.05, 1.0, 1.0]))
    initial_covariance: Array = field(
        default_factory=lambda: np.array([0.01, 0.01, 0.01, 0.01, 0.1, 0.1])
    )
    baseline: float = 0.5
    max_baseline: float = 2.0
    gate_probability: float | None = gate_probability_field()

    def __post_init__(self) -> None:
        self.process_noise = as_variances("process_noise", self.process_noise)
        self.initial_covariance = as_variances(
            "initial_covariance", self.initial_covariance, positive=True
        )
        self.baseline = check_scalar("baseline", self.baseline, positive=True)
        self.max_baseline = check_scalar("max_baseline", self.max_baseline, positive=True)
        if self.max_baseline < self.baseline:
            raise ValueError(
                f"max_baseline: must be >= baseline ({self.baseline}), got {self.max_baseline}"
            )
        self.gate_probability = check_gate_probability("gate_probability", self.gate_probability)

    def to_core(self) -> _core.VelocityMrseParams:
        """The C++ options struct."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.VelocityMrseParams()
        p.process_noise = self.process_noise
        p.initial_covariance = self.initial_covariance
        p.baseline = self.baseline
        p.max_baseline = self.max_baseline
        p.gate_probability = self.gate_probability
        p.validate()
        return p

    def replace(self, **changes: Any) -> VelocityMrseParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


def _time(t: Any, name: str = "t") -> float:
    return check_time(name, t)


def _neighbour_arrays(
    z: ArrayLike,
    R: ArrayLike,
    p: ArrayLike | None,
    p_cov: ArrayLike | None,
    v: ArrayLike | None,
    v_cov: ArrayLike | None,
    ids: ArrayLike | None,
) -> tuple[Any, ...]:
    z_ = as_array("z", z, (None, 2), magnitude=True)
    k = z_.shape[0]
    R_ = as_covariances("R", R, k) if k else np.zeros((0, 2, 2))
    p_ = as_array("p", p, (k, 2), magnitude=True) if p is not None else np.zeros((k, 2))
    v_ = as_array("v", v, (k, 2), magnitude=True) if v is not None else np.zeros((k, 2))

    def psd(name: str, c: ArrayLike | None) -> Array:
        if c is None:
            return np.zeros((k, 2, 2))
        return as_psd_covariances(name, c, k)

    ids_ = as_int_array("ids", ids, (k,)) if ids is not None else np.arange(k, dtype=np.int64)
    if k > 1:
        # The same neighbour twice in one update would be applied twice as independent
        # information (VelocityEstimator.step refuses it too).
        order = np.argsort(ids_, kind="stable")
        dup = np.flatnonzero(ids_[order][1:] == ids_[order][:-1])
        if dup.size:
            j = int(np.min(order[dup + 1]))
            raise ValueError(f"ids: duplicate id {int(ids_[j])} at index {j}")
    return ids_, p_, psd("p_cov", p_cov), v_, psd("v_cov", v_cov), z_, R_


def self_position_from_neighbours(
    p: ArrayLike, z: ArrayLike, R: ArrayLike, p_cov: ArrayLike | None = None
) -> DerivedMeasurement | None:
    """Self-position x^U of the focal UAV from mutual perception.

    Every observed neighbour i gives ``x_i = p_i - z_i`` (its modelled position in L minus
    the measured relative position) with covariance ``C_i = p_cov_i + R_i``; they are
    combined by information: ``R_U = (sum C_i^-1)^-1``, ``x^U = R_U sum C_i^-1 x_i``.

    Parameters
    ----------
    p : array (k, 2)
        Neighbours' modelled positions in L [m] at the measurement time (the prior of their
        track, i.e. before this measurement is fed to the neighbour bank).
    z : array (k, 2)
        Measured relative positions, neighbour minus self [m].
    R : array (k, 2, 2)
        Covariances of z (SPD).
    p_cov : array (k, 2, 2), optional
        Covariances of p (positive semi-definite; zeros = exactly known neighbours).

    Returns
    -------
    DerivedMeasurement or None
        None when k = 0.
    """
    if p is None:
        raise ValueError("p: the neighbours' modelled positions (k, 2) are required, got None")
    ids, p_, pc, v_, vc, z_, R_ = _neighbour_arrays(z, R, p, p_cov, None, None, None)
    out = _core.self_position_from_neighbours(ids, p_, pc, v_, vc, z_, R_)
    if out is None:
        return None
    return DerivedMeasurement(np.asarray(out[0]), np.asarray(out[1]), int(out[2]))


class _FilterBase(BuiltFromParams[Any]):
    """Shared wrapper of the two C++ MRSE filters; subclasses name their two types."""

    _f: Any
    _params_type: type
    _core_type: Any

    def __init__(self, params: Any = None, t0: float = 0.0, x0: ArrayLike | None = None) -> None:
        p = self._take_params(params, self._params_type)
        x = as_array("x0", x0, (6,), magnitude=True) if x0 is not None else np.zeros(6)
        self._f = self._core_type(p.to_core(), _time(t0, "t0"), x)

    def set_input(self, v_d: ArrayLike) -> None:
        """Hold the input ``u = v_d`` (2,) [m/s] from now on (zero-order hold)."""
        self._f.set_input(as_array("v_d", v_d, (2,), magnitude=True))

    def predict(self, t: float, v_d: ArrayLike | None = None) -> None:
        """Predict to ``t`` (>= :attr:`stamp`). With ``v_d`` it is held over the interval."""
        if v_d is None:
            self._f.predict(_time(t))
        else:
            self._f.predict(_time(t), as_array("v_d", v_d, (2,), magnitude=True))

    def update_acceleration(self, t: float, a: ArrayLike, R: ArrayLike) -> MrseUpdate:
        """IMU lateral acceleration ``a`` (2,) [m/s^2] with covariance ``R`` (h_a = 1)."""
        s, nis = self._f.update_acceleration(
            _time(t), as_array("a", a, (2,), magnitude=True), as_covariance("R", R)
        )
        return MrseUpdate(MrseStatus(s), float(nis))

    def update_neighbours(
        self,
        t: float,
        z: ArrayLike,
        R: ArrayLike,
        p: ArrayLike | None = None,
        p_cov: ArrayLike | None = None,
        v: ArrayLike | None = None,
        v_cov: ArrayLike | None = None,
        ids: ArrayLike | None = None,
    ) -> MrseUpdate:
        """Update from the neighbours observed at ``t`` (k rows).

        ``z`` (k, 2) relative positions (neighbour minus self) with covariances ``R``
        (k, 2, 2); ``p``/``p_cov`` the neighbours' modelled positions in L and their
        covariances, ``v``/``v_cov`` their velocities (the velocity MRSE needs them),
        ``ids`` (k,) their ids (default 0..k-1). Missing covariances are zero.
        """
        args = _neighbour_arrays(z, R, p, p_cov, v, v_cov, ids)
        s, nis = self._f.update_neighbours(_time(t), *args)
        return MrseUpdate(MrseStatus(s), float(nis))

    @property
    def state(self) -> Array:
        """State estimate ``[x, y, vx, vy, ax, ay]`` (6,) in L."""
        return np.asarray(self._f.state())

    @property
    def covariance(self) -> Array:
        """State covariance (6, 6)."""
        return np.asarray(self._f.covariance())

    @property
    def stamp(self) -> float:
        """Time [s] the state refers to."""
        return float(self._f.stamp())

    def reset(self, t0: float, x0: ArrayLike, P0: ArrayLike) -> None:
        """Restart at stamp ``t0`` with state ``x0`` (6,) and covariance ``P0`` (6, 6)."""
        self._f.reset(
            _time(t0, "t0"), as_array("x0", x0, (6,), magnitude=True), as_array("P0", P0, (6, 6))
        )

    def __repr__(self) -> str:
        x = np.array2string(self.state, precision=3)
        return f"{type(self).__name__}(t={self.stamp:.3f}, x={x})"


class EnhancedMrse(_FilterBase):
    """The Enhanced MRSE: focal-UAV LKF of eq:focal_model.

    ``x_k = A x_{k-1} + B u_k + w_k`` with ``u_k = v_d``, ``e_d = exp(-dt / tau)``, A and B
    as in the paper; measurements by H^f: self-position x^U (h_p = 1) and IMU lateral
    acceleration (h_a = 1); correction eq:corr1 .. eq:corr3.

    Parameters
    ----------
    params : EnhancedMrseParams, optional
    t0 : float
        Stamp of the initial state [s].
    x0 : array (6,), optional
        Initial state (default: at rest at the origin of L).
    """

    _params_type = EnhancedMrseParams
    _core_type = _core.EnhancedMrse

    def update_neighbours(
        self,
        t: float,
        z: ArrayLike,
        R: ArrayLike,
        p: ArrayLike | None = None,
        p_cov: ArrayLike | None = None,
        v: ArrayLike | None = None,
        v_cov: ArrayLike | None = None,
        ids: ArrayLike | None = None,
    ) -> MrseUpdate:
        """x^U from :func:`self_position_from_neighbours` (``p`` required), then h_p = 1.

        ``z`` (k, 2), ``R`` (k, 2, 2): relative positions and covariances; ``p`` (k, 2),
        ``p_cov`` (k, 2, 2): the neighbours' modelled (prior) positions in L. ``v``,
        ``v_cov`` and ``ids`` are accepted for the common interface and not used.
        """
        if p is None:
            raise ValueError("p: the EnhancedMrse needs the neighbours' modelled positions")
        return super().update_neighbours(t, z, R, p, p_cov, v, v_cov, ids)

    def update_position(self, t: float, z: ArrayLike, R: ArrayLike) -> MrseUpdate:
        """Self-position measurement x^U ``z`` (2,) [m] with covariance ``R`` (h_p = 1)."""
        z_ = as_array("z", z, (2,), magnitude=True)
        s, nis = self._f.update_position(_time(t), z_, as_covariance("R", R))
        return MrseUpdate(MrseStatus(s), float(nis))

    @property
    def input(self) -> Array:
        """The held input v_d (2,)."""
        return np.asarray(self._f.input())


class VelocityMrse(_FilterBase):
    """The earlier, velocity-only MRSE (horyna2022estimation, as taken here).

    Each observed neighbour i gives a self-velocity
    ``v_i - (z_i(t) - z_i(t - T)) / T`` (its velocity minus the relative velocity over a
    window ``T >= baseline``), combined by information and fused with the IMU acceleration
    in a constant-acceleration LKF. No input model, no position measurement: the position
    is the integral of the velocity estimate. ``v_d`` is accepted and ignored.

    Equations: the neighbour model of sec. II-A applied to the focal UAV, i.e. the
    transition A of eq:model_info, the prediction of the neighbour filters (the first
    eq:pred: ``x = A x``, ``P = A P A^T + diag(process_noise) dt``), the rows ``h_v = 1``
    of eq:meas_matrix for the self-velocity and ``h_a = 1`` of H^f for the IMU, and the
    correction eq:corr1 .. eq:corr3. Self-velocity updates pass the chi-square(2) gate of
    ``gate_probability``; IMU updates are not gated.

    Parameters
    ----------
    params : VelocityMrseParams, optional
        Defaults to ``VelocityMrseParams()``.
    t0 : float
        Stamp of the initial state [s], finite and >= 0.
    x0 : array (6,), optional
        Initial state ``[x, y, vx, vy, ax, ay]`` in L, finite (default: at rest at the
        origin of L).

    Raises
    ------
    ValueError
        ``params`` is not a :class:`VelocityMrseParams` (names ``params``); ``t0``
        negative or not finite (names ``t0``); ``x0`` of the wrong shape or not
        finite (names ``x0``).

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> f = swarmfly.VelocityMrse()  # at rest, velocity variance 0.01 (m/s)^2
    >>> f.update_velocity(0.1, v=[5.0, 0.0], R=np.eye(2) * 0.01).status.name
    'GATED'
    >>> f.update_velocity(0.2, v=[0.2, 0.0], R=np.eye(2) * 0.01).status.name
    'APPLIED'
    >>> bool(0.0 < f.state[2] < 0.2)  # vx pulled from 0 towards the measured 0.2 m/s
    True
    """

    _params_type = VelocityMrseParams
    _core_type = _core.VelocityMrse

    def update_neighbours(
        self,
        t: float,
        z: ArrayLike,
        R: ArrayLike,
        p: ArrayLike | None = None,
        p_cov: ArrayLike | None = None,
        v: ArrayLike | None = None,
        v_cov: ArrayLike | None = None,
        ids: ArrayLike | None = None,
    ) -> MrseUpdate:
        """Self-velocity from the neighbours' velocities ``v`` (required) and ids.

        Each id's relative position ``z`` is differenced against its anchor (at least
        ``baseline`` old); the self-velocities are combined by information and applied.
        ``ids`` (k,) must identify the neighbours across calls (default 0..k-1).
        """
        if v is None:
            raise ValueError("v: the VelocityMrse needs the neighbours' velocities")
        return super().update_neighbours(t, z, R, p, p_cov, v, v_cov, ids)

    def update_velocity(self, t: float, v: ArrayLike, R: ArrayLike) -> MrseUpdate:
        """Self-velocity measurement ``v`` (2,) [m/s] with covariance ``R`` (h_v = 1)."""
        v_ = as_array("v", v, (2,), magnitude=True)
        s, nis = self._f.update_velocity(_time(t), v_, as_covariance("R", R))
        return MrseUpdate(MrseStatus(s), float(nis))


# ------------------------------------------------------------------ batched replay


class MrseEventKind(enum.IntEnum):
    """Row kinds of an :class:`MrseEventLog`.

    Attributes
    ----------
    INPUT : int
        0: z = v_d: predict to t, then hold v_d
    POSITION : int
        1: self-position x^U (z, R); EnhancedMrse only
    ACCELERATION : int
        2: IMU acceleration (z, R)
    VELOCITY : int
        3: self-velocity (z, R); VelocityMrse only
    NEIGHBOUR : int
        4: one observed neighbour; rows with equal t form one update
    """

    INPUT = 0
    POSITION = 1
    ACCELERATION = 2
    VELOCITY = 3
    NEIGHBOUR = 4


@dataclass
class MrseEventLog:
    """A time-ordered event log in structure-of-arrays form (n rows).

    Attributes
    ----------
    t : array (n,)
        Stamps [s], finite, >= 0, non-decreasing.
    kind : int array (n,)
        :class:`MrseEventKind` of each row.
    z : array (n, 2)
        v_d, measurement, or relative position (neighbour rows).
    R : array (n, 2, 2)
        Covariance of z (SPD); ignored for input rows (give any SPD matrix, e.g. identity).
    ids, nb_p, nb_p_cov, nb_v, nb_v_cov : arrays (n,), (n, 2), (n, 2, 2), (n, 2), (n, 2, 2)
        Neighbour rows only: id, modelled position and covariance, velocity and covariance.
        Default zeros.
    """

    t: Array
    kind: NDArray[np.int8]
    z: Array
    R: Array
    ids: NDArray[np.int64] | None = None
    nb_p: Array | None = None
    nb_p_cov: Array | None = None
    nb_v: Array | None = None
    nb_v_cov: Array | None = None

    def __post_init__(self) -> None:
        self.t = as_times("t", self.t)
        n = self.t.shape[0]
        kind = as_int_array("kind", self.kind, (n,))
        if np.any((kind < 0) | (kind > 4)):
            raise ValueError(f"kind: must be 0..4, got {kind[(kind < 0) | (kind > 4)][0]}")
        self.kind = kind.astype(np.int8)
        self.z = as_array("z", self.z, (n, 2), magnitude=True)
        R = as_array("R", self.R, (n, 2, 2))
        meas = self.kind != 0
        if np.any(meas):
            as_covariances("R", R[meas])
        self.R = R
        self.ids = (
            as_int_array("ids", self.ids, (n,)) if self.ids is not None else np.zeros(n, np.int64)
        )
        zeros2, zeros22 = np.zeros((n, 2)), np.zeros((n, 2, 2))
        self.nb_p = as_array("nb_p", self.nb_p, (n, 2)) if self.nb_p is not None else zeros2
        self.nb_v = as_array("nb_v", self.nb_v, (n, 2)) if self.nb_v is not None else zeros2.copy()
        self.nb_p_cov = (
            as_array("nb_p_cov", self.nb_p_cov, (n, 2, 2)) if self.nb_p_cov is not None else zeros22
        )
        self.nb_v_cov = (
            as_array("nb_v_cov", self.nb_v_cov, (n, 2, 2))
            if self.nb_v_cov is not None
            else zeros22.copy()
        )
        # The neighbour rows' values as update_neighbours checks them (positions bounded,
        # covariances symmetric PSD), named by log row; the other rows are not read.
        nb = (self.kind == MrseEventKind.NEIGHBOUR)[:, None]
        if nb.any():
            for name in ("nb_p", "nb_v"):
                as_array(name, np.where(nb, getattr(self, name), 0.0), (n, 2), magnitude=True)
            for name in ("nb_p_cov", "nb_v_cov"):
                as_psd_covariances(name, np.where(nb[:, :, None], getattr(self, name), 0.0), n)
        if n > 1 and np.any(np.diff(self.t) < 0):
            i = int(np.argmax(np.diff(self.t) < 0)) + 1
            raise ValueError(
                f"t: must be non-decreasing, t[{i}] = {self.t[i]} < t[{i - 1}] = {self.t[i - 1]}"
            )

    def __len__(self) -> int:
        return int(self.t.shape[0])


class MrseReplayResult(NamedTuple):
    """History of a :func:`replay_mrse`: row i is the filter just after log row i.

    Attributes
    ----------
    state : ndarray of float64
        (n, 6) state ``[x, y, vx, vy, ax, ay]`` in L
    covariance : ndarray of float64
        (n, 6, 6) state covariance
    nis : ndarray of float64
        (n,), NaN where no update was computed
    status : ndarray of int8
        (n,), :class:`MrseStatus`
    """

    state: Array
    covariance: Array
    nis: Array
    status: NDArray[np.int8]


def _filled(name: str, a: NDArray[Any] | None) -> NDArray[Any]:
    """A field of :class:`MrseEventLog` that ``__post_init__`` filled (ValueError naming it
    when it was set to None afterwards)."""
    if a is None:
        raise ValueError(f"log.{name}: is None; MrseEventLog fills it with zeros when not given")
    return a


def _core_rows(log: MrseEventLog) -> tuple[Any, Any, Any, Any, Any, Any, Any, Any, Any]:
    """The log's arrays in the order of the core's replays."""
    return (
        log.t,
        log.kind,
        _filled("ids", log.ids),
        log.z,
        log.R,
        _filled("nb_p", log.nb_p),
        _filled("nb_p_cov", log.nb_p_cov),
        _filled("nb_v", log.nb_v),
        _filled("nb_v_cov", log.nb_v_cov),
    )


def replay_mrse(
    params: EnhancedMrseParams | VelocityMrseParams,
    log: MrseEventLog,
    t0: float = 0.0,
    x0: ArrayLike | None = None,
) -> MrseReplayResult:
    """Run an event log through a fresh filter in one C++ call (GIL released).

    The filter is :class:`EnhancedMrse` for :class:`EnhancedMrseParams` and
    :class:`VelocityMrse` for :class:`VelocityMrseParams`. Rows are applied in order as
    the single-step methods would: an INPUT row predicts to ``t`` and then holds
    ``u = v_d = z`` (eq:focal_model; the second eq:pred, ``x = A x + B u``); every
    measurement row predicts to its stamp and corrects by eq:corr1 .. eq:corr3 with the
    rows of H^f (POSITION ``h_p = 1``, ACCELERATION ``h_a = 1``) or, for the velocity
    MRSE, ``h_v = 1`` (VELOCITY); consecutive NEIGHBOUR rows with equal ``t`` form one
    :meth:`EnhancedMrse.update_neighbours` / :meth:`VelocityMrse.update_neighbours` call.

    Parameters
    ----------
    params : EnhancedMrseParams or VelocityMrseParams
        Picks the filter and its parameters.
    log : MrseEventLog
        n rows, stamps non-decreasing; see :class:`MrseEventLog` for the fields.
    t0 : float
        Stamp of the initial state [s], finite, >= 0 and <= ``log.t[0]``.
    x0 : array (6,), optional
        Initial state ``[x, y, vx, vy, ax, ay]`` in L, finite (default zeros).

    Returns
    -------
    MrseReplayResult
        ``state`` (n, 6) and ``covariance`` (n, 6, 6) just after each row (rows of a
        neighbour group before its last hold the state before the group's update); ``nis``
        (n,), NaN where no update was computed; ``status`` (n,) :class:`MrseStatus`,
        SKIPPED on input rows and on the non-last rows of a neighbour group.

    Raises
    ------
    ValueError
        ``log`` is not an :class:`MrseEventLog` (names ``log``); ``params`` of another type
        (names ``params``); the first stamp before ``t0`` (names ``t``); VELOCITY rows for
        the Enhanced MRSE or POSITION rows for the velocity MRSE (names ``kind``); ``t0``
        negative or not finite (names ``t0``); ``x0`` of the wrong shape or not finite
        (names ``x0``); a row the filter refuses (names the field).

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> K = swarmfly.MrseEventKind
    >>> log = swarmfly.MrseEventLog(t=[0.0, 0.1], kind=[K.INPUT, K.POSITION],
    ...                             z=[[5.0, 0.0], [0.05, 0.0]], R=np.stack([np.eye(2)] * 2))
    >>> out = swarmfly.replay_mrse(swarmfly.EnhancedMrseParams(), log)
    >>> [swarmfly.MrseStatus(s).name for s in out.status]
    ['SKIPPED', 'APPLIED']
    >>> out.state.shape, out.covariance.shape
    ((2, 6), (2, 6, 6))
    """
    if not isinstance(log, MrseEventLog):
        raise ValueError(f"log: must be an MrseEventLog, got {type(log).__name__}")
    x = as_array("x0", x0, (6,), magnitude=True) if x0 is not None else np.zeros(6)
    t0 = _time(t0, "t0")
    if len(log) and log.t[0] < t0:
        raise ValueError(f"t: first stamp {log.t[0]} is before t0 = {t0}")
    if isinstance(params, EnhancedMrseParams):
        if np.any(log.kind == MrseEventKind.VELOCITY):
            raise ValueError("kind: VELOCITY rows are not measurements of the EnhancedMrse")
        out = _core.replay_enhanced(params.to_core(), t0, x, *_core_rows(log))
    elif isinstance(params, VelocityMrseParams):
        if np.any(log.kind == MrseEventKind.POSITION):
            raise ValueError("kind: POSITION rows are not measurements of the VelocityMrse")
        out = _core.replay_velocity(params.to_core(), t0, x, *_core_rows(log))
    else:
        raise ValueError(
            f"params: must be EnhancedMrseParams or VelocityMrseParams, got {type(params).__name__}"
        )
    return MrseReplayResult(out["state"], out["covariance"], out["nis"], out["status"])


# ------------------------------------------------------------------ adaptive fusion


def lambda_estimate(c_f: float, C_f: float, age_sum: float, t_A: float) -> float:
    """eq:lambdat: ``lambda_e = (c_f / C_f) * (sum_i t_i / (t_A C_f))``, not clipped.

    Parameters
    ----------
    c_f : float
        Current number of tracked features, in ``[0, C_f]`` (as for :class:`AdaptiveFusion`).
    C_f : float
        Maximum number of features (> 0).
    age_sum : float
        ``sum_i t_i``: total time the current features have been tracked [s] (>= 0).
    t_A : float
        Average track age [s] (> 0).
    """
    C = check_scalar("C_f", C_f, positive=True)
    # eq:lambdat: 0 <= c_f <= C_f; a larger count would give a plausible, wrong lambda_e.
    c = check_scalar("c_f", c_f, nonnegative=True)
    if c > C:
        raise ValueError(f"c_f: must be <= C_f = {C!r}, got {c_f!r}")
    return float(
        _core.lambda_estimate(
            c,
            C,
            check_scalar("age_sum", age_sum, nonnegative=True),
            check_scalar("t_A", t_A, positive=True),
        )
    )


def lambda_step(lambda_prev: float, lambda_e: float, q: float, dt: float) -> float:
    """eq:lambda: move ``lambda_prev`` by ``q dt`` towards ``lambda_e``, stopping at it.

    eq:lambda steps ``lambda_{k-1} -+ q dt`` towards ``lambda_e``; its cases would jump
    past lambda_e and chatter around it, so the step is shortened to land on it:
    ``lambda_k = clip(lambda_prev + clip(lambda_e - lambda_prev, -q dt, q dt), 0, 1)``
    (docs/model.md).

    Parameters
    ----------
    lambda_prev : float
        lambda_{k-1}, finite (any value; the result is clipped).
    lambda_e : float
        lambda_e of eq:lambdat, finite (not clipped here).
    q : float
        Rate of change [1/s], finite and > 0.
    dt : float
        Time step [s], finite and >= 0.

    Returns
    -------
    float
        lambda_k, in [0, 1].

    Raises
    ------
    ValueError
        A non-finite value, ``q <= 0`` or ``dt < 0`` (names ``lambda_prev``,
        ``lambda_e``, ``q`` or ``dt``).

    Examples
    --------
    >>> import swarmfly
    >>> round(swarmfly.lambda_step(1.0, 0.2, q=0.5, dt=0.1), 12)  # one step of q dt
    0.95
    >>> swarmfly.lambda_step(0.25, 0.2, q=0.5, dt=0.1)  # lands on lambda_e, no overshoot
    0.2
    """
    return float(
        _core.lambda_step(
            check_scalar("lambda_prev", lambda_prev),
            check_scalar("lambda_e", lambda_e),
            check_scalar("q", q, positive=True),
            check_scalar("dt", dt, nonnegative=True),
        )
    )


@dataclass
class AdaptiveFusionParams:
    """Parameters of :class:`AdaptiveFusion` (eq:lambda, eq:lambdat, eq:fusion).

    Parameters
    ----------
    rate : float
        q of eq:lambda [1/s] (> 0).
    max_features : float
        C_f of eq:lambdat (> 0): VINS-Mono's maximum feature count.
    age_average_time : float
        t_A is an exponential running average of the mean track age with this time
        constant [s]; ``math.inf`` gives the plain mean of all frames.
    initial_age_average : float
        Prior of t_A [s] (> 0).
    initial_lambda : float
        lambda at the first step, in [0, 1].
    """

    rate: float = 0.5
    max_features: float = 200.0
    age_average_time: float = 30.0
    initial_age_average: float = 1.0
    initial_lambda: float = 1.0

    def __post_init__(self) -> None:
        self.rate = check_scalar("rate", self.rate, positive=True)
        self.max_features = check_scalar("max_features", self.max_features, positive=True)
        self.age_average_time = check_scalar(
            "age_average_time", self.age_average_time, positive=True, allow_inf=True
        )
        self.initial_age_average = check_scalar(
            "initial_age_average", self.initial_age_average, positive=True
        )
        self.initial_lambda = check_scalar("initial_lambda", self.initial_lambda, lo=0.0, hi=1.0)

    def to_core(self) -> _core.AdaptiveFusionParams:
        """The C++ options struct."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.AdaptiveFusionParams()
        p.rate = self.rate
        p.max_features = self.max_features
        p.age_average_time = self.age_average_time
        p.initial_age_average = self.initial_age_average
        p.initial_lambda = self.initial_lambda
        p.validate()
        return p

    def replace(self, **changes: Any) -> AdaptiveFusionParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


class FusedState(NamedTuple):
    """Output of one :meth:`AdaptiveFusion.step` (eq:fusion).

    Attributes
    ----------
    p : ndarray of float64
        (2,) fused position in L [m]
    v : ndarray of float64
        (2,) fused velocity [m/s]
    a : ndarray of float64
        (2,) fused acceleration [m/s^2]
    lam : float
        lambda_k of eq:lambda
    lam_e : float
        lambda_e of eq:lambdat, clipped to [0, 1]
    t_A : float
        Running average track age [s]
    """

    p: Array
    v: Array
    a: Array
    lam: float
    lam_e: float
    t_A: float


def _fused(d: dict[str, Any]) -> FusedState:
    return FusedState(
        np.asarray(d["p"]),
        np.asarray(d["v"]),
        np.asarray(d["a"]),
        float(d["lambda"]),
        float(d["lambda_e"]),
        float(d["t_A"]),
    )


def _vio_vec(name: str, value: ArrayLike, ok: bool, shape: tuple[int | None, ...]) -> Array:
    return as_array(name, value, shape, finite=ok, magnitude=ok)


def _count_bound(params: AdaptiveFusionParams) -> tuple[int, str]:
    """The largest feature count c_f (eq:lambdat: 0 <= c_f <= C_f) and its explanation.

    C_f bounds c_f in the core too; checking it here, on the caller's exact integer,
    keeps a huge count from wrapping when it is narrowed to the core's ``int``.
    """
    hi = min(INT32_MAX, math.floor(params.max_features))
    return hi, f" (C_f = max_features = {params.max_features:g})"


class AdaptiveFusion(BuiltFromParams[AdaptiveFusionParams]):
    """Adaptive fusion of VIO with the Enhanced MRSE for one agent.

    Each :meth:`step` updates the running average track age t_A, computes lambda_e by
    eq:lambdat (clipped to [0, 1]; 0 while VIO is declared failed), moves lambda towards it
    at rate q (eq:lambda, stopping at it) and returns the fused state of eq:fusion.

    Parameters
    ----------
    params : AdaptiveFusionParams, optional
    """

    def __init__(self, params: AdaptiveFusionParams | None = None) -> None:
        self._f = _core.AdaptiveFusion(
            self._take_params(params, AdaptiveFusionParams, "an").to_core()
        )

    def step(
        self,
        dt: float,
        vio_p: ArrayLike,
        vio_v: ArrayLike,
        vio_a: ArrayLike,
        count: int,
        age_sum: float,
        mrse_state: ArrayLike,
        ok: bool = True,
    ) -> FusedState:
        """One fusion step ``dt`` [s] after the previous one (ignored at the first).

        Parameters
        ----------
        dt : float
            >= 0.
        vio_p, vio_v, vio_a : array (2,)
            VIO position, velocity, acceleration in L (may be NaN when ``ok`` is False).
        count : int
            c_f, tracked features (0 <= count <= C_f).
        age_sum : float
            Sum of the tracked features' ages t_i [s] (>= 0).
        mrse_state : array (6,)
            The Enhanced MRSE state at the same instant.
        ok : bool
            False when VIO is declared failed: its output is not used. A bool (or
            ``numpy.bool_``); anything else raises.
        """
        ok = check_bool("ok", ok)
        hi, why = _count_bound(self._params)
        out = self._f.step(
            check_scalar("dt", dt, nonnegative=True),
            _vio_vec("vio_p", vio_p, ok, (2,)),
            _vio_vec("vio_v", vio_v, ok, (2,)),
            _vio_vec("vio_a", vio_a, ok, (2,)),
            check_int("count", count, 0, hi, why=why),
            check_scalar("age_sum", age_sum, nonnegative=True),
            ok,
            as_array("mrse_state", mrse_state, (6,), magnitude=True),
        )
        return _fused(out)

    @property
    def last(self) -> FusedState:
        """The output of the last step (initial values before the first)."""
        return _fused(self._f.last())

    def reset(self) -> None:
        """Back to the initial lambda and t_A; the next step starts afresh."""
        self._f.reset()

    def __repr__(self) -> str:
        s = self.last
        return f"AdaptiveFusion(lambda={s.lam:.3f}, lambda_e={s.lam_e:.3f}, t_A={s.t_A:.3f})"


class FusionResult(NamedTuple):
    """History of a :func:`fuse_replay` (n steps).

    Attributes
    ----------
    p : ndarray of float64
        (n, 2) fused position in L after each step [m] (eq:fusion)
    v : ndarray of float64
        (n, 2) fused velocity [m/s]
    a : ndarray of float64
        (n, 2) fused acceleration [m/s^2]
    lam : ndarray of float64
        (n,) lambda_k of eq:lambda
    lam_e : ndarray of float64
        (n,) lambda_e of eq:lambdat, clipped to [0, 1]
    t_A : ndarray of float64
        (n,) running average track age [s]
    """

    p: Array
    v: Array
    a: Array
    lam: Array
    lam_e: Array
    t_A: Array


def fuse_replay(
    params: AdaptiveFusionParams,
    dt: ArrayLike,
    vio_p: ArrayLike,
    vio_v: ArrayLike,
    vio_a: ArrayLike,
    count: ArrayLike,
    age_sum: ArrayLike,
    mrse_state: ArrayLike,
    ok: ArrayLike | None = None,
) -> FusionResult:
    """Run n fusion steps of one agent in one C++ call (GIL released).

    Row k is one :meth:`AdaptiveFusion.step` of a fresh :class:`AdaptiveFusion`: lambda_e
    by eq:lambdat (clipped to [0, 1]; 0 where ``ok`` is False), lambda by eq:lambda (rate
    q = ``params.rate``, stopping at lambda_e) and the fused state by eq:fusion,
    ``p_F += lambda dp_V + (1 - lambda) dp_M``, ``v_F = lambda v_V + (1 - lambda) v_M``,
    ``a_F`` likewise. The first row ignores ``dt``: lambda is ``params.initial_lambda``
    and ``p_F = lambda p_V + (1 - lambda) p_M``.

    Parameters
    ----------
    params : AdaptiveFusionParams
        q, C_f, the t_A average and the initial lambda.
    dt : array (n,)
        Time since the previous row [s], finite, >= 0 (ignored on the first row).
    vio_p, vio_v, vio_a : array (n, 2)
        VIO position [m], velocity [m/s] and acceleration [m/s^2] in L; finite where
        ``ok`` is True, anything (e.g. NaN) where it is False.
    count : int array (n,)
        c_f, tracked features, integers in [0, floor(C_f)].
    age_sum : array (n,)
        ``sum_i t_i`` of the tracked features [s], finite, >= 0.
    mrse_state : array (n, 6)
        The Enhanced MRSE state ``[x, y, vx, vy, ax, ay]`` at each row, finite.
    ok : bool array (n,), optional
        False where VIO is declared failed (its output unused). Default all True.

    Returns
    -------
    FusionResult
        ``p``, ``v``, ``a`` (n, 2): fused state; ``lam`` (n,): lambda_k; ``lam_e`` (n,):
        lambda_e clipped to [0, 1]; ``t_A`` (n,): running average track age [s].

    Raises
    ------
    ValueError
        ``params`` of another type (names ``params``), or a wrong shape, dtype, sign or
        non-finite value (names the array: ``dt``, ``ok``, ``vio_p``, ``vio_v``,
        ``vio_a``, ``count``, ``age_sum``, ``mrse_state``).

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> n = 3
    >>> out = swarmfly.fuse_replay(swarmfly.AdaptiveFusionParams(), dt=np.full(n, 0.1),
    ...     vio_p=np.zeros((n, 2)), vio_v=np.zeros((n, 2)), vio_a=np.zeros((n, 2)),
    ...     count=np.zeros(n, int), age_sum=np.zeros(n), mrse_state=np.zeros((n, 6)))
    >>> out.lam.round(12).tolist()  # no features: lambda_e = 0, lambda falls at q = 0.5/s
    [1.0, 0.95, 0.9]
    """
    if not isinstance(params, AdaptiveFusionParams):
        raise ValueError(f"params: must be an AdaptiveFusionParams, got {type(params).__name__}")
    dt_ = as_array("dt", dt, (None,), nonnegative=True)
    n = dt_.shape[0]
    ok_ = np.ones(n, bool) if ok is None else as_bool_array("ok", ok, (n,))

    def vio(name: str, val: ArrayLike) -> Array:
        arr = as_array(name, val, (n, 2), finite=False)
        if not np.all(np.abs(arr[ok_]) <= MAGNITUDE_MAX):  # False for NaN
            raise ValueError(
                f"{name}: must be finite and at most 1e150 in magnitude where ok is True"
            )
        return np.where(ok_[:, None], arr, 0.0)

    vios = (vio("vio_p", vio_p), vio("vio_v", vio_v), vio("vio_a", vio_a))
    hi, why = _count_bound(params)
    cnt = as_int_array("count", count, (n,), lo=0, hi=hi, why=why)  # so the int32 cast is exact
    out = _core.fuse_replay(
        params.to_core(),
        dt_,
        *vios,
        cnt.astype(np.int32),
        as_array("age_sum", age_sum, (n,), nonnegative=True),
        np.ascontiguousarray(ok_),
        as_array("mrse_state", mrse_state, (n, 6), magnitude=True),
    )
    return FusionResult(out["p"], out["v"], out["a"], out["lambda"], out["lambda_e"], out["t_A"])
