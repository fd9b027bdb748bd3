"""Pure-NumPy reference of the neighbour filter bank (eq:model .. eq:pred).

Same behaviour as :class:`swarmfly.NeighbourBank`, written as the paper writes it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..filters import NeighbourFilterParams, UpdateStatus

#: Relative tolerance of ``max_velocity_lag`` (of it and of the track's stamp), as the core's
#: ``kStampTolerance``.
STAMP_TOLERANCE = 1e-9


def stamp_bound(bound: float, t: float) -> float:
    """The largest difference of stamps ``bound`` admits next to the stamp ``t`` (the core's
    ``stamp_bound``): stamps built by adding periods round."""
    return bound + STAMP_TOLERANCE * (bound + abs(t))


def A_matrix(dt: float) -> NDArray[np.float64]:
    """State matrix A of eq:model_info."""
    A = np.eye(6)
    A[0, 2] = A[1, 3] = A[2, 4] = A[3, 5] = dt
    A[0, 4] = A[1, 5] = dt**2 / 2
    return A


def H_matrix(h_p: int, h_v: int) -> NDArray[np.float64]:
    """Measurement matrix H of eq:meas_matrix (h_p != h_v)."""
    assert h_p != h_v
    H = np.zeros((2, 6))
    H[0, 0] = H[1, 1] = h_p
    H[0, 2] = H[1, 3] = h_v
    return H


class ReferenceTrack:
    def __init__(
        self, t: float, z: NDArray[np.float64], R: NDArray[np.float64], P0: NDArray[np.float64]
    ):
        self.t = t
        self.t_last_position = t
        self.x = np.zeros(6)
        self.x[:2] = z
        self.P = np.diag(P0).astype(float)
        self.P[:2, :2] = R

    def predict(self, t: float, q: NDArray[np.float64]) -> None:
        """eq:pred with Q = diag(q) * dt."""
        dt = t - self.t
        if dt <= 0:
            return
        A = A_matrix(dt)
        self.x = A @ self.x
        self.P = A @ self.P @ A.T + np.diag(q) * dt
        self.t = t


class ReferenceBank:
    """Dictionary of :class:`ReferenceTrack`, one per UAV id."""

    def __init__(self, params: NeighbourFilterParams):
        self.params = params
        p = params.gate_probability
        self.gate = -2.0 * np.log1p(-p) if p is not None else np.inf
        self.tracks: dict[int, ReferenceTrack] = {}

    def predict(self, t: float) -> None:
        """Every track to ``t``; the tracks without a position for longer than the timeout
        are dropped."""
        timeout = self.params.timeout
        self.tracks = {k: tr for k, tr in self.tracks.items() if t - tr.t_last_position <= timeout}
        for tr in self.tracks.values():
            tr.predict(t, self.params.process_noise)

    def update(self, uav_id: int, t: float, kind: int, z, R) -> tuple[UpdateStatus, float]:
        z = np.asarray(z, float)
        R = np.asarray(R, float)
        tr = self.tracks.get(uav_id)
        if tr is not None and t - tr.t_last_position > self.params.timeout:
            del self.tracks[uav_id]
            tr = None
        if tr is None:
            if kind != 0:
                return UpdateStatus.NO_TRACK, np.nan
            self.tracks[uav_id] = ReferenceTrack(t, z, R, self.params.initial_covariance)
            return UpdateStatus.CREATED, np.nan
        if t < tr.t:
            lag = tr.t - t
            if kind == 0 or lag > stamp_bound(self.params.max_velocity_lag, tr.t):
                return UpdateStatus.OUT_OF_ORDER, np.nan
            # A late velocity, v(t) = v(tr.t) - lag a(tr.t) - w_v + lag w_a (eq:model_info
            # backward, w ~ N(0, diag(q) lag)): the interval's noise added to R.
            H = H_matrix(0, 1)
            H[0, 4] = H[1, 5] = -lag
            q = np.asarray(self.params.process_noise)
            R = R + np.diag(q[2:4] + lag**2 * q[4:6]) * lag
        else:
            tr.predict(t, self.params.process_noise)
            H = H_matrix(1, 0) if kind == 0 else H_matrix(0, 1)
        nu = z - H @ tr.x
        S = H @ tr.P @ H.T + R
        nis = float(nu @ np.linalg.solve(S, nu))
        if nis > self.gate:
            return UpdateStatus.GATED, nis
        K = tr.P @ H.T @ np.linalg.inv(S)  # eq:corr1
        tr.x = tr.x + K @ nu  # eq:corr2
        tr.P = tr.P - K @ H @ tr.P  # eq:corr3
        tr.P = 0.5 * (tr.P + tr.P.T)
        if kind == 0:
            tr.t_last_position = t
        return UpdateStatus.APPLIED, nis


def replay_reference(params: NeighbourFilterParams, t, uav_id, kind, z, R):
    """Reference of :func:`swarmfly.replay`: returns (state (n,6), cov (n,6,6), nis, status)."""
    bank = ReferenceBank(params)
    n = len(t)
    state = np.full((n, 6), np.nan)
    cov = np.full((n, 6, 6), np.nan)
    nis = np.full(n, np.nan)
    status = np.zeros(n, np.int8)
    for i in range(n):
        s, v = bank.update(int(uav_id[i]), float(t[i]), int(kind[i]), z[i], R[i])
        status[i], nis[i] = s, v
        tr = bank.tracks.get(int(uav_id[i]))
        if tr is not None:
            state[i], cov[i] = tr.x, tr.P
    return state, cov, nis, status
