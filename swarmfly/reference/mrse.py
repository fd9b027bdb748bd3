"""Pure-NumPy reference of the Enhanced MRSE and its adaptive VIO fusion.

Written as the paper writes it: eq:focal_model (A, B, e_d), H^f, the prediction and the
correction eq:corr1 .. eq:corr3, the self-position from mutual perception, eq:lambdat,
eq:lambda and eq:fusion. Same behaviour as :class:`swarmfly.EnhancedMrse` and
:class:`swarmfly.AdaptiveFusion`; slow on purpose.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..mrse import AdaptiveFusionParams, EnhancedMrseParams

Array = NDArray[np.float64]


# ------------------------------------------------------------------ eq:focal_model


def A_focal(dt: float, tau: float, velocity_from_acceleration: bool = True) -> Array:
    """State matrix A of eq:focal_model, e_d = exp(-dt / tau).

    ``velocity_from_acceleration=False`` zeroes A[2, 4] and A[3, 5] (the consistent
    first-order variant, see :class:`swarmfly.EnhancedMrseParams`).
    """
    e_d = math.exp(-dt / tau)
    c = dt if velocity_from_acceleration else 0.0
    return np.array(
        [
            [1, 0, dt, 0, dt**2 / 2, 0],
            [0, 1, 0, dt, 0, dt**2 / 2],
            [0, 0, e_d, 0, c, 0],
            [0, 0, 0, e_d, 0, c],
            [0, 0, 0, 0, 1, 0],
            [0, 0, 0, 0, 0, 1],
        ],
        dtype=float,
    )


def B_focal(dt: float, tau: float) -> Array:
    """Input matrix B of eq:focal_model (input u = v_d)."""
    e_d = math.exp(-dt / tau)
    B = np.zeros((6, 2))
    B[2, 0] = B[3, 1] = 1 - e_d
    return B


def H_focal(h_p: int, h_a: int) -> Array:
    """Measurement matrix H^f (h_p: self-position x^U, h_a: IMU acceleration; h_p != h_a)."""
    assert h_p != h_a
    H = np.zeros((2, 6))
    H[0, 0] = H[1, 1] = h_p
    H[0, 4] = H[1, 5] = h_a
    return H


def self_position(p: Array, p_cov: Array, z: Array, R: Array) -> tuple[Array, Array]:
    """x^U = information-weighted mean of p_i - z_i with covariances p_cov_i + R_i."""
    info = np.zeros((2, 2))
    vec = np.zeros(2)
    for p_i, P_i, z_i, R_i in zip(p, p_cov, z, R):
        C_inv = np.linalg.inv(P_i + R_i)
        info += C_inv
        vec += C_inv @ (p_i - z_i)
    # float64 throughout; asarray (no copy) because the type checker sees floating[Any].
    R_U = np.asarray(np.linalg.inv(info), dtype=np.float64)
    return np.asarray(R_U @ vec, dtype=np.float64), R_U


class ReferenceEnhancedMrse:
    """The focal LKF of eq:focal_model, one equation per line."""

    def __init__(self, params: EnhancedMrseParams, t0: float = 0.0, x0: Array | None = None):
        self.params = params
        self.t = t0
        self.x = np.zeros(6) if x0 is None else np.asarray(x0, float).copy()
        self.P = np.diag(params.initial_covariance).astype(float)
        self.u = np.zeros(2)
        p = params.gate_probability
        self.gate = -2.0 * math.log1p(-p) if p is not None else math.inf

    def predict(self, t: float, v_d: Array | None = None) -> None:
        if v_d is not None:
            self.u = np.asarray(v_d, float)
        dt = t - self.t
        if dt <= 0:
            return
        A = A_focal(dt, self.params.tau, self.params.velocity_from_acceleration)
        B = B_focal(dt, self.params.tau)
        self.x = A @ self.x + B @ self.u
        self.P = A @ self.P @ A.T + np.diag(self.params.process_noise) * dt
        self.t = t

    def update(self, t: float, h_p: int, h_a: int, z: Array, R: Array) -> float:
        self.predict(t)
        H = H_focal(h_p, h_a)
        nu = z - H @ self.x
        S = H @ self.P @ H.T + R
        nis = float(nu @ np.linalg.solve(S, nu))
        if h_p and nis > self.gate:
            return nis
        K = self.P @ H.T @ np.linalg.inv(S)  # eq:corr1
        self.x = self.x + K @ nu  # eq:corr2
        self.P = self.P - K @ H @ self.P  # eq:corr3
        self.P = 0.5 * (self.P + self.P.T)
        return nis


# ------------------------------------------------------------------ eq:lambdat, eq:lambda


def lambda_e(c_f: float, C_f: float, t_i: Array | float, t_A: float) -> float:
    """eq:lambdat: (c_f / C_f) * (sum_i t_i / (t_A C_f)), unclipped.

    ``t_i`` is either the ages of the tracked features or already their sum.
    """
    age_sum = float(np.sum(t_i))
    if c_f == 0.0 or age_sum == 0.0:  # as the core: no features, no confidence (0 * inf)
        return 0.0
    return (c_f / C_f) * (age_sum / (t_A * C_f))


def lambda_next(lam_prev: float, lam_e: float, q: float, dt: float) -> float:
    """eq:lambda, with the last step shortened so that lambda stops at lambda_e; in [0, 1]."""
    if lam_prev > lam_e:
        lam = max(lam_prev - q * dt, lam_e)
    elif lam_prev < lam_e:
        lam = min(lam_prev + q * dt, lam_e)
    else:
        lam = lam_prev
    return min(max(lam, 0.0), 1.0)


class ReferenceFusion:
    """eq:lambdat + eq:lambda + eq:fusion for one agent (same conventions as the C++)."""

    def __init__(self, params: AdaptiveFusionParams):
        self.params = params
        self.lam = params.initial_lambda
        self.t_A = params.initial_age_average
        self.n_ages = 1.0
        self.started = False
        self.prev_vio_ok = False
        self.prev_p_V = np.zeros(2)
        self.prev_p_M = np.zeros(2)
        self.p_F = np.zeros(2)

    def step(self, dt, p_V, v_V, a_V, c_f, age_sum, ok, x_M):
        par = self.params
        if not self.started:
            dt = 0.0
        x_M = np.asarray(x_M, float)
        p_M, v_M, a_M = x_M[0:2], x_M[2:4], x_M[4:6]
        # running average track age t_A
        if ok and c_f > 0:
            mean_age = age_sum / c_f
            if math.isinf(par.age_average_time):
                self.n_ages += 1
                w = 1.0 / self.n_ages
            else:
                w = 1.0 - math.exp(-dt / par.age_average_time)
            self.t_A += w * (mean_age - self.t_A)
        t_A = max(self.t_A, 1e-9)  # the core's kAgeAverageFloor
        lam_e = min(max(lambda_e(c_f, par.max_features, age_sum, t_A), 0.0), 1.0) if ok else 0.0
        if self.started:
            self.lam = lambda_next(self.lam, lam_e, par.rate, dt)
        lam = self.lam
        # eq:fusion
        if ok:
            p_V, v_V, a_V = (np.asarray(a, float) for a in (p_V, v_V, a_V))
        if not self.started:
            self.p_F = lam * p_V + (1 - lam) * p_M if ok else p_M.copy()
        else:
            dp_M = p_M - self.prev_p_M
            dp_V = p_V - self.prev_p_V if (ok and self.prev_vio_ok) else dp_M
            self.p_F = self.p_F + lam * dp_V + (1 - lam) * dp_M
        v_F = lam * v_V + (1 - lam) * v_M if ok else v_M.copy()
        a_F = lam * a_V + (1 - lam) * a_M if ok else a_M.copy()
        self.prev_p_M = p_M.copy()
        if ok:
            self.prev_p_V = p_V.copy()
        self.prev_vio_ok = bool(ok)
        self.started = True
        return self.p_F.copy(), v_F, a_F, lam, lam_e, self.t_A


def fuse_reference(params: AdaptiveFusionParams, dt, vio_p, vio_v, vio_a, count, age_sum, ok, mrse):
    """Reference of :func:`swarmfly.fuse_replay`: (p, v, a, lambda, lambda_e, t_A) arrays."""
    f = ReferenceFusion(params)
    n = len(dt)
    p, v, a = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
    lam, lam_e, t_A = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        p[k], v[k], a[k], lam[k], lam_e[k], t_A[k] = f.step(
            dt[k], vio_p[k], vio_v[k], vio_a[k], int(count[k]), age_sum[k], bool(ok[k]), mrse[k]
        )
    return p, v, a, lam, lam_e, t_A
