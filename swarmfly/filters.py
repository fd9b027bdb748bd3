"""The bank of neighbour Kalman filters: the paper's *Data collector* (eq:model .. eq:pred).

Each observed UAV (oUAV) gets one linear Kalman filter with state
``[x, y, vx, vy, ax, ay]`` in the focal UAV's frame L, the constant-acceleration
transition ``A(dt)`` of eq:model_info and the adaptive measurement matrix of
eq:meas_matrix: relative position (``h_p = 1``) from mutual perception, or velocity
(``h_v = 1``) communicated or estimated by :class:`swarmfly.VelocityEstimator`.

Examples
--------
>>> import numpy as np, swarmfly
>>> bank = swarmfly.NeighbourBank(swarmfly.NeighbourFilterParams())
>>> bank.update_position(7, t=0.0, z=[10.0, 2.0], R=np.eye(2) * 0.5).status.name
'CREATED'
>>> bank.ids
[7]
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._validate import (
    INT64_MAX,
    INT64_MIN,
    TIME_MAX,
    BuiltFromParams,
    as_array,
    as_covariance,
    as_covariances,
    as_int_array,
    as_times,
    as_variances,
    check_bool,
    check_gate_probability,
    check_required_keys,
    check_scalar,
    check_time,
    gate_probability_field,
)

__all__ = [
    "BankStats",
    "MeasurementKind",
    "MeasurementLog",
    "NeighbourBank",
    "NeighbourFilterParams",
    "ReplayResult",
    "UpdateResult",
    "UpdateStatus",
    "replay",
]


class MeasurementKind(enum.IntEnum):
    """Which rows of eq:meas_matrix a measurement observes.

    Attributes
    ----------
    POSITION : int
        0: h_p = 1: relative position (UVDAR)
    VELOCITY : int
        1: h_v = 1: velocity (communicated or estimated)
    """

    POSITION = 0
    VELOCITY = 1


class UpdateStatus(enum.IntEnum):
    """What the bank did with one measurement.

    Attributes
    ----------
    APPLIED : int
        0: predicted to the stamp, then corrected (eq:corr1 .. eq:corr3)
    CREATED : int
        1: first position of an id: a track was created from it
    GATED : int
        2: NIS beyond the Mahalanobis gate: rejected
    OUT_OF_ORDER : int
        3: a position older than its track's stamp, or a velocity older by more than
        ``max_velocity_lag``: rejected, state unchanged (a velocity less late is applied,
        retrodicted to the track's stamp: APPLIED)
    NO_TRACK : int
        4: velocity for an id without a track: ignored
    """

    APPLIED = 0
    CREATED = 1
    GATED = 2
    OUT_OF_ORDER = 3
    NO_TRACK = 4


class UpdateResult(NamedTuple):
    """Outcome of one update: its :class:`UpdateStatus` and NIS (NaN if not computed).

    Attributes
    ----------
    status : UpdateStatus
        What the bank did with the measurement.
    nis : float
        Normalised innovation squared (2 dof) of the update; NaN if not computed
        (created, out of order, no track).
    """

    status: UpdateStatus
    nis: float


class BankStats(NamedTuple):
    """Counters of a bank (or of one replay).

    Attributes
    ----------
    updates : int
        Corrections applied
    created : int
        Tracks created
    gated : int
        Measurements rejected by the gate
    rejected : int
        Out-of-order measurements rejected
    dropped : int
        Tracks dropped after ``timeout`` without a position
    no_track : int
        Velocity measurements of unknown ids
    late : int
        Late velocities applied at their track's stamp (counted in ``updates`` too)
    """

    updates: int
    created: int
    gated: int
    rejected: int
    dropped: int
    no_track: int
    late: int


def _vec6(name: str, value: Any) -> NDArray[np.float64]:
    return as_variances(name, value)


@dataclass
class NeighbourFilterParams:
    """Parameters shared by every filter of a :class:`NeighbourBank`.

    Parameters
    ----------
    process_noise : array (6,)
        Diagonal of Q as a *rate* for ``[x, y, vx, vy, ax, ay]`` (m^2/s, (m/s)^2/s,
        (m/s^2)^2/s); the prediction adds ``diag(process_noise) * dt`` (eq:pred), so the noise
        added grows with the time predicted, not with the number of calls (to first order:
        a split interval gives a slightly larger covariance, docs/model/bank.md). Entries >= 0 and at
        most 1e30 (beyond, a prediction's variance overflows the innovation's determinant;
        time stamps are likewise at most 1e10 s).
    initial_covariance : array (6,)
        Diagonal of P of a new track. Its position block is replaced by the first
        measurement's R; velocity and acceleration start at zero with these variances.
        Entries > 0 and at most 1e30.
    timeout : float
        Seconds without a position update after which a track is dropped.
    max_velocity_lag : float
        A velocity stamped at most this many seconds before its track's stamp (a message
        that reaches the bank after its track was predicted past the message's stamp: in
        the onboard stack, one that arrives in a later control period, late by whole
        periods) is applied at the track's stamp, retrodicted through the model; an older
        one is rejected (``OUT_OF_ORDER``). The bound admits a relative ``1e-9`` of itself
        and of the track's stamp (stamps built by adding periods round). Set it to at least
        the radio latency rounded up to whole periods. The
        retrodiction leaves out the correlation of the interval's noise with the state,
        which grows with the lag (a track fed only late velocities: NEES 6.0 / 6.6 / 8.0 of
        6 at 0.05 / 0.2 / 0.5 s); default 0.2 s (two control periods), 0 applies none. At
        most 1e10 s.
    gate_probability : float or None
        Mahalanobis gate: an update whose NIS exceeds the chi-square (2 dof) quantile of
        this probability is rejected and counted. ``None`` or 1 disables the gate (a scenario
        file writes 1: TOML has no null).
    """

    process_noise: NDArray[np.float64] = field(
        default_factory=lambda: np.array([0.01, 0.01, 0.1, 0.1, 2.0, 2.0])
    )
    initial_covariance: NDArray[np.float64] = field(
        default_factory=lambda: np.array([1.0, 1.0, 9.0, 9.0, 4.0, 4.0])
    )
    timeout: float = 2.0
    max_velocity_lag: float = 0.2
    gate_probability: float | None = gate_probability_field()

    def __post_init__(self) -> None:
        self.process_noise = _vec6("process_noise", self.process_noise)
        self.initial_covariance = as_variances(
            "initial_covariance", self.initial_covariance, positive=True
        )
        self.timeout = check_scalar("timeout", self.timeout, positive=True)
        self.max_velocity_lag = check_scalar(
            "max_velocity_lag", self.max_velocity_lag, nonnegative=True, hi=TIME_MAX
        )
        self.gate_probability = check_gate_probability("gate_probability", self.gate_probability)

    def to_core(self) -> _core.NeighbourFilterParams:
        """The C++ options struct (validated once more on the C++ side)."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.NeighbourFilterParams()
        p.process_noise = self.process_noise
        p.initial_covariance = self.initial_covariance
        p.timeout = self.timeout
        p.max_velocity_lag = self.max_velocity_lag
        p.gate_probability = self.gate_probability
        p.validate()
        return p

    def replace(self, **changes: Any) -> NeighbourFilterParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


def _time(name: str, t: Any) -> float:
    return check_time(name, t)


class NeighbourBank(BuiltFromParams[NeighbourFilterParams]):
    """A bank of neighbour Kalman filters keyed by integer UAV id (eq:model .. eq:pred).

    A track is created on an id's first position measurement and dropped after
    ``params.timeout`` seconds without one. Every update predicts the track to the
    measurement's stamp and corrects it; two measurements with the same stamp are
    applied one after the other (the paper's ``h_p != h_v``). A position older than its
    track's stamp is rejected and counted; a velocity up to ``max_velocity_lag`` late (a
    message that arrived after its track was predicted past its stamp) is applied at the track's stamp
    through the model, ``v(t - lag) = v - lag a`` with the process noise of the lag added to
    R, and counted as ``late``.

    Parameters
    ----------
    params : NeighbourFilterParams, optional
        Filter parameters; defaults to ``NeighbourFilterParams()``.
    """

    def __init__(self, params: NeighbourFilterParams | None = None) -> None:
        self._bank = _core.NeighbourBank(self._take_params(params, NeighbourFilterParams).to_core())

    def predict(self, t: float) -> None:
        """Predict every track to time ``t`` (eq:pred) and drop the timed-out ones.

        ``t`` must be finite, >= 0 and not earlier than the previous ``predict``.
        """
        self._bank.predict(_time("t", t))

    def _update(
        self, kind: MeasurementKind, uav_id: int, t: float, z: ArrayLike, R: ArrayLike
    ) -> UpdateResult:
        uid = int(as_int_array("uav_id", uav_id, ()))
        status, nis = self._bank.update(
            uid,
            _time("t", t),
            int(kind),
            as_array("z", z, (2,), magnitude=True),
            as_covariance("R", R),
        )
        return UpdateResult(UpdateStatus(status), float(nis))

    def update_position(self, uav_id: int, t: float, z: ArrayLike, R: ArrayLike) -> UpdateResult:
        """Correct with a relative position ``z`` (2,) [m] with covariance ``R`` (2, 2).

        Rows ``h_p = 1`` of eq:meas_matrix; creates the track of a new id.
        """
        return self._update(MeasurementKind.POSITION, uav_id, t, z, R)

    def update_velocity(self, uav_id: int, t: float, z: ArrayLike, R: ArrayLike) -> UpdateResult:
        """Correct with a velocity ``z`` (2,) [m/s] with covariance ``R`` (2, 2).

        Rows ``h_v = 1`` of eq:meas_matrix. An id without a track is ignored
        (status ``NO_TRACK``): velocities alone never create a track.
        """
        return self._update(MeasurementKind.VELOCITY, uav_id, t, z, R)

    @property
    def ids(self) -> list[int]:
        """Ids of the current tracks, ascending."""
        return list(self._bank.ids())

    def __contains__(self, uav_id: object) -> bool:
        return (
            isinstance(uav_id, (int, np.integer))
            and not isinstance(uav_id, bool)
            and INT64_MIN <= int(uav_id) <= INT64_MAX
            and self._bank.contains(int(uav_id))
        )

    def __len__(self) -> int:
        return int(self._bank.size())

    def _require(self, uav_id: int) -> int:
        uid = int(as_int_array("uav_id", uav_id, ()))
        if not self._bank.contains(uid):
            raise KeyError(f"uav_id: no track for id {uid}; tracks are {self.ids}")
        return uid

    def state(self, uav_id: int) -> NDArray[np.float64]:
        """State estimate ``[x, y, vx, vy, ax, ay]`` (6,) of a track. KeyError if unknown."""
        return np.asarray(self._bank.state(self._require(uav_id)))

    def covariance(self, uav_id: int) -> NDArray[np.float64]:
        """State covariance (6, 6) of a track. KeyError if unknown."""
        return np.asarray(self._bank.covariance(self._require(uav_id)))

    def stamp(self, uav_id: int) -> float:
        """Time to which a track's state refers. KeyError if unknown."""
        return float(self._bank.stamp(self._require(uav_id)))

    @property
    def stats(self) -> BankStats:
        """Counters: updates, created, gated, rejected, dropped, no_track, late."""
        return BankStats(**self._bank.stats())

    def reset(self) -> None:
        """Forget every track and counter."""
        self._bank.reset()

    def __repr__(self) -> str:
        return f"NeighbourBank(tracks={self.ids}, stats={tuple(self.stats)})"


@dataclass
class MeasurementLog:
    """A time-ordered measurement log in structure-of-arrays form.

    Attributes
    ----------
    t : array (n,)
        Stamps [s], finite, >= 0, non-decreasing.
    uav_id : int array (n,)
        Observed UAV of each row.
    kind : int array (n,)
        :class:`MeasurementKind` of each row (0 position, 1 velocity).
    z : array (n, 2)
        Measured relative position [m] or velocity [m/s] in frame L.
    R : array (n, 2, 2)
        Covariance of each row, symmetric positive definite.
    """

    t: NDArray[np.float64]
    uav_id: NDArray[np.int64]
    kind: NDArray[np.int8]
    z: NDArray[np.float64]
    R: NDArray[np.float64]

    def __post_init__(self) -> None:
        self.t = as_times("t", self.t)
        n = self.t.shape[0]
        self.uav_id = as_int_array("uav_id", self.uav_id, (n,))
        kind = as_int_array("kind", self.kind, (n,))
        if np.any((kind != 0) & (kind != 1)):
            raise ValueError(
                f"kind: must be 0 (position) or 1 (velocity), got {kind[(kind != 0) & (kind != 1)][0]}"
            )
        self.kind = kind.astype(np.int8)
        self.z = as_array("z", self.z, (n, 2), magnitude=True)
        self.R = as_covariances("R", self.R, n)
        if n > 1 and np.any(np.diff(self.t) < 0):
            i = int(np.argmax(np.diff(self.t) < 0)) + 1
            raise ValueError(
                f"t: must be non-decreasing, t[{i}] = {self.t[i]} < t[{i - 1}] = {self.t[i - 1]}"
            )

    def __len__(self) -> int:
        return int(self.t.shape[0])


class ReplayResult(NamedTuple):
    """History of a :func:`replay`: row i is the track of ``log.uav_id[i]`` after row i.

    Attributes
    ----------
    state : ndarray of float64
        (n, 6) state ``[x, y, vx, vy, ax, ay]`` in L, NaN where the id had no track
    covariance : ndarray of float64
        (n, 6, 6) state covariance (NaN likewise); (0, 6, 6) without
        ``store_covariance``
    nis : ndarray of float64
        (n,), NaN where not computed
    status : ndarray of int8
        (n,), :class:`UpdateStatus`
    stats : BankStats
        The bank's counters at the end of the replay.
    """

    state: NDArray[np.float64]
    covariance: NDArray[np.float64]
    nis: NDArray[np.float64]
    status: NDArray[np.int8]
    stats: BankStats


def replay(
    params: NeighbourFilterParams,
    log: MeasurementLog | dict[str, Any],
    *,
    store_covariance: bool = True,
) -> ReplayResult:
    """Run a whole measurement log through a fresh bank in one C++ call (GIL released).

    Row i is applied as :meth:`NeighbourBank.update_position` (kind 0, ``h_p = 1``) or
    :meth:`NeighbourBank.update_velocity` (kind 1, ``h_v = 1``) of eq:meas_matrix would
    apply it: the track of ``uav_id[i]`` is predicted to ``t[i]`` by eq:pred
    (``x = A x``, ``P = A P A^T + diag(process_noise) dt`` with A of eq:model_info), then
    corrected by eq:corr1 .. eq:corr3 (``K = P H^T (H P H^T + R)^-1``, ``x += K (z - H x)``,
    ``P -= K H P``), unless the update is gated, out of order, the track is new (created
    from the position, no correction) or missing (a velocity of an unknown id). A track
    whose last position is more than ``params.timeout`` older than the row is dropped
    first.

    Parameters
    ----------
    params : NeighbourFilterParams
        The bank's Q, initial covariance, timeout and gate.
    log : MeasurementLog or mapping with keys t, uav_id, kind, z, R
        n rows: ``t`` (n,) [s], finite, >= 0, non-decreasing; ``uav_id`` (n,) int64;
        ``kind`` (n,) 0 (position) or 1 (velocity); ``z`` (n, 2) relative position [m] or
        velocity [m/s] in frame L, finite; ``R`` (n, 2, 2) covariances, SPD. A mapping is
        turned into a :class:`MeasurementLog` (same checks).
    store_covariance : bool
        Keep the (n, 6, 6) covariance history; ``False`` returns an empty (0, 6, 6)
        array and saves memory and time on long logs.

    Returns
    -------
    ReplayResult
        State (n, 6) and covariance (n, 6, 6) of the row's track after the row (NaN where
        the id had no track), NIS (n,) (NaN where not computed), status (n,)
        (:class:`UpdateStatus`), and the bank's counters.

    Raises
    ------
    ValueError
        ``params`` is not a :class:`NeighbourFilterParams` (names ``params``), ``log`` is
        neither a log nor a dict (names ``log``), or a field of the log is invalid (names
        it: ``t``, ``uav_id``, ``kind``, ``z``, ``R``, ``store_covariance``).
    KeyError
        A mapping ``log`` with an unknown key, or without one of ``t``, ``uav_id``, ``kind``,
        ``z``, ``R``.

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> log = {"t": [0.0, 0.1], "uav_id": [3, 3], "kind": [0, 0],
    ...        "z": [[10.0, 0.0], [10.5, 0.0]], "R": np.stack([np.eye(2)] * 2)}
    >>> out = swarmfly.replay(swarmfly.NeighbourFilterParams(), log)
    >>> [swarmfly.UpdateStatus(s).name for s in out.status]
    ['CREATED', 'APPLIED']
    >>> out.covariance.shape
    (2, 6, 6)
    """
    if not isinstance(params, NeighbourFilterParams):
        raise ValueError(f"params: must be a NeighbourFilterParams, got {type(params).__name__}")
    if not isinstance(log, MeasurementLog):
        if not isinstance(log, dict):
            raise ValueError(f"log: must be a MeasurementLog or a dict, got {type(log).__name__}")
        unknown = set(log) - {"t", "uav_id", "kind", "z", "R"}
        if unknown:
            raise KeyError(f"log: unknown keys {sorted(unknown)}")
        check_required_keys("log", log, MeasurementLog)
        log = MeasurementLog(**log)
    out = _core.replay(
        params.to_core(),
        log.t,
        log.uav_id,
        log.kind,
        log.z,
        log.R,
        store_covariance=check_bool("store_covariance", store_covariance),
    )
    return ReplayResult(
        out["state"], out["covariance"], out["nis"], out["status"], BankStats(**out["stats"])
    )
