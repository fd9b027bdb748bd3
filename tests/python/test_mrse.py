"""Enhanced MRSE (eq:focal_model), adaptive VIO fusion (eq:lambda, eq:lambdat, eq:fusion)
and the velocity-only MRSE baseline, on a simulated 2-D flight generated here.

The flight: the focal UAV flies 200 m at 5 m/s (a first-order velocity response to a
commanded v_d with a lateral weave), with four formation neighbours at ~13 m whose states
are known exactly in L; UVDAR-like anisotropic Gaussian relative-position noise at 10 Hz,
IMU acceleration noise at 100 Hz, and a VIO whose features are tracks with births and
exponential lifetimes and whose position drifts (slowly while it tracks features, fast
while it has none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import swarmfly
from swarmfly.reference import mrse as ref

TAU = 0.5  # s, velocity time constant of the simulated UAV (= the filter's tau)
V_CRUISE = 5.0  # m/s
DISTANCE = 200.0  # m
DT_IMU = 0.01  # s (100 Hz)
DT_FRAME = 0.1  # s (10 Hz UVDAR, control, VIO)
SIGMA_IMU = 0.08 / math.sqrt(DT_IMU)  # 0.08 m/s^2/sqrt(Hz) noise density -> per sample
OFFSETS = np.array([[13.0, 0.0], [-13.0, 0.0], [0.0, 13.0], [0.0, -13.0]])
C_F = 200
VIO_FAIL_ACC = 0.25  # m/s^2: the velocity-bias growth of VIO while it tracks no feature


@dataclass
class Flight:
    t_imu: np.ndarray  # (m,)
    p: np.ndarray  # (m, 2) truth
    v: np.ndarray
    a: np.ndarray
    imu: np.ndarray  # (m, 2) measured acceleration
    frame_idx: np.ndarray  # (k,) indices into t_imu of the 10 Hz frames
    v_d: np.ndarray  # (k, 2) command issued at each frame
    nb_p: np.ndarray  # (k, N, 2) neighbour truth positions in L
    nb_v: np.ndarray  # (k, N, 2)
    z: np.ndarray  # (k, N, 2) measured relative positions
    R: np.ndarray  # (k, N, 2, 2)
    vio_p: np.ndarray  # (k, 2)
    vio_v: np.ndarray
    vio_a: np.ndarray
    count: np.ndarray  # (k,) int
    age_sum: np.ndarray  # (k,)


def _first_order(p, v, v_d, h):
    e = math.exp(-h / TAU)
    p_new = p + v_d * h + (v - v_d) * TAU * (1 - e)
    v_new = v_d + (v - v_d) * e
    return p_new, v_new


def _uvdar_cov(rel):
    """UVDAR, 3 markers: radial sigma 0.10 d, lateral 0.012 d (DESIGN.md); rel (..., 2)."""
    d = np.linalg.norm(rel, axis=-1, keepdims=True)
    u = rel / d
    n = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    radial = (0.10 * d[..., None]) ** 2 * np.einsum("...i,...j->...ij", u, u)
    lateral = (0.012 * d[..., None]) ** 2 * np.einsum("...i,...j->...ij", n, n)
    return radial + lateral


def simulate(seed: int, failure: tuple[float, float] | None = None) -> Flight:
    rng = np.random.default_rng(seed)
    T = DISTANCE / V_CRUISE + 2.0  # ramp-up time included
    k_frames = round(T / DT_FRAME)
    per = round(DT_FRAME / DT_IMU)
    m = k_frames * per + 1
    t = np.arange(m) * DT_IMU
    p = np.zeros((m, 2))
    v = np.zeros((m, 2))
    a = np.zeros((m, 2))
    n_nb = len(OFFSETS)
    nbp = OFFSETS.copy()
    nbv = np.zeros((n_nb, 2))
    phases = rng.uniform(0, 2 * np.pi, n_nb)
    out_nb_p, out_nb_v, v_d_all = [], [], []
    for k in range(k_frames):
        tk = k * DT_FRAME
        ramp = min(1.0, tk / 4.0)
        v_d = np.array([V_CRUISE * ramp, 0.6 * math.sin(2 * math.pi * tk / 8.0)])
        nb_vd = np.stack(
            [
                np.full(n_nb, V_CRUISE * ramp),
                0.4 * np.sin(2 * np.pi * tk / 9.0 + phases),
            ],
            axis=1,
        )
        v_d_all.append(v_d)
        out_nb_p.append(nbp.copy())
        out_nb_v.append(nbv.copy())
        for j in range(per):
            i = k * per + j
            a[i] = (v_d - v[i]) / TAU
            p[i + 1], v[i + 1] = _first_order(p[i], v[i], v_d, DT_IMU)
        a[(k + 1) * per] = (v_d - v[(k + 1) * per]) / TAU
        nbp, nbv = _first_order(nbp, nbv, nb_vd, DT_FRAME)
    frame_idx = np.arange(k_frames) * per
    # the neighbours' frame-k states belong to t_k (recorded before the integration step)
    nb_p = np.array(out_nb_p)
    nb_v = np.array(out_nb_v)
    imu = a + rng.normal(0, SIGMA_IMU, a.shape)
    rel = nb_p - p[frame_idx][:, None, :]
    R = _uvdar_cov(rel)
    L = np.linalg.cholesky(R)
    z = rel + np.einsum("kiab,kib->kia", L, rng.normal(size=rel.shape))
    # VIO: feature tracks with Poisson births and exponential lifetimes (mean 2 s)
    births: list[float] = []
    deaths: list[float] = []
    count = np.zeros(k_frames, np.int64)
    age_sum = np.zeros(k_frames)
    drift = np.zeros(2)
    bias_v = np.zeros(2)
    acc_dir = rng.normal(size=2)
    acc_dir /= np.linalg.norm(acc_dir)
    was_failed = False
    vio_p = np.zeros((k_frames, 2))
    vio_v = np.zeros((k_frames, 2))
    vio_a = np.zeros((k_frames, 2))
    for k in range(k_frames):
        tk = k * DT_FRAME
        failed = failure is not None and failure[0] <= tk < failure[1]
        keep = [i for i in range(len(births)) if deaths[i] > tk and not failed]
        births = [births[i] for i in keep]
        deaths = [deaths[i] for i in keep]
        if not failed:
            n_new = min(rng.poisson(95.0 * DT_FRAME) if k else 180, C_F - len(births))
            for _ in range(n_new):
                births.append(tk)
                deaths.append(tk + rng.exponential(2.0))
        count[k] = len(births)
        age_sum[k] = float(np.sum(tk - np.array(births))) if births else 0.0
        if failed:
            bias_v += VIO_FAIL_ACC * acc_dir * DT_FRAME  # IMU-only dead reckoning
        elif was_failed:
            bias_v = np.zeros(2)  # VIO re-initialised: the velocity bias is gone, the drift stays
        else:
            bias_v = 0.9 * bias_v + rng.normal(0, 0.01, 2)
        was_failed = failed
        drift += bias_v * DT_FRAME
        i = frame_idx[k]
        vio_p[k] = p[i] + drift
        vio_v[k] = v[i] + bias_v + rng.normal(0, 0.02, 2)
        vio_a[k] = a[i] + rng.normal(0, 0.1, 2)
    return Flight(
        t,
        p,
        v,
        a,
        imu,
        frame_idx,
        np.array(v_d_all),
        nb_p,
        nb_v,
        z,
        R,
        vio_p,
        vio_v,
        vio_a,
        count,
        age_sum,
    )


def event_log(fl: Flight, *, position_sigma_nb: float = 0.0) -> swarmfly.MrseEventLog:
    """The flight as an MrseEventLog: at every 10 Hz frame the command (applied from
    then on), the neighbours; at 100 Hz the IMU."""
    t, kind, z, R, ids, nb_p, nb_v = [], [], [], [], [], [], []
    R_imu = np.eye(2) * SIGMA_IMU**2
    per = round(DT_FRAME / DT_IMU)
    n_nb = len(OFFSETS)
    for i, ti in enumerate(fl.t_imu):
        if i % per == 0 and i // per < len(fl.v_d):
            k = i // per
            t.append(ti), kind.append(0), z.append(fl.v_d[k]), R.append(np.eye(2))
            ids.append(0), nb_p.append(np.zeros(2)), nb_v.append(np.zeros(2))
        if i > 0:
            t.append(ti), kind.append(2), z.append(fl.imu[i]), R.append(R_imu)
            ids.append(0), nb_p.append(np.zeros(2)), nb_v.append(np.zeros(2))
        if i % per == 0 and 0 < i // per < len(fl.v_d):
            k = i // per
            for j in range(n_nb):
                t.append(ti), kind.append(4), z.append(fl.z[k, j]), R.append(fl.R[k, j])
                ids.append(j), nb_p.append(fl.nb_p[k, j]), nb_v.append(fl.nb_v[k, j])
    n = len(t)
    return swarmfly.MrseEventLog(
        t=np.array(t),
        kind=np.array(kind),
        z=np.array(z),
        R=np.array(R),
        ids=np.array(ids),
        nb_p=np.array(nb_p),
        nb_p_cov=np.zeros((n, 2, 2)),
        nb_v=np.array(nb_v),
        nb_v_cov=np.zeros((n, 2, 2)),
    )


def frame_states(log: swarmfly.MrseEventLog, res: swarmfly.MrseReplayResult, fl: Flight):
    """Filter state and covariance right after each frame's last update (k >= 1)."""
    # last row at each frame stamp
    frame_t = fl.t_imu[fl.frame_idx]
    last = np.searchsorted(log.t, frame_t, side="right") - 1
    return res.state[last], res.covariance[last]


MRSE_PARAMS = swarmfly.EnhancedMrseParams(
    tau=TAU,
    process_noise=np.array([1e-4, 1e-4, 0.02, 0.02, 2.0, 2.0]),
    initial_covariance=np.array([1e-4, 1e-4, 1e-4, 1e-4, 1e-2, 1e-2]),
    gate_probability=None,
)
VEL_PARAMS = swarmfly.VelocityMrseParams(
    process_noise=np.array([0.0, 0.0, 0.02, 0.02, 2.0, 2.0]),
    initial_covariance=np.array([1e-4, 1e-4, 1e-4, 1e-4, 1e-2, 1e-2]),
    baseline=0.5,
    gate_probability=None,
)

# t_A's prior is the simulated mean track lifetime (2 s), so lambda starts where it settles
FUSION_PARAMS = swarmfly.AdaptiveFusionParams(rate=0.5, max_features=C_F, initial_age_average=2.0)
# The bound on the self-position error asserted over the 200 m flights [m]. With the
# neighbours exactly known, x^U's error is the relative-measurement noise alone: at 13 m
# the UVDAR lateral sigma is 0.012 * 13 = 0.16 m, and the four neighbours' lateral
# directions cover both axes, so one epoch's x^U has sigma <= 0.16 m per axis (0.11 m
# measured, test_self_position_sigma_is_set_by_the_lateral_uvdar_noise); 1.0 m is
# > 6 of those sigmas. An estimator that stays below it for 40 s does not drift; the
# VIO alone (10 s without features, 0.25 m/s^2 bias growth: 12.5 m) and a pure velocity
# integration do.
ERROR_BOUND = 1.0


def truth_states(fl: Flight) -> np.ndarray:
    return np.concatenate([fl.p, fl.v, fl.a], axis=1)[fl.frame_idx]


def run_enhanced(fl: Flight, params=MRSE_PARAMS):
    log = event_log(fl)
    res = swarmfly.replay_mrse(params, log)
    return frame_states(log, res, fl)


def run_fusion(fl: Flight, X: np.ndarray, ok: np.ndarray | None = None):
    dt = np.full(len(X), DT_FRAME)
    dt[0] = 0.0
    return swarmfly.fuse_replay(
        FUSION_PARAMS, dt, fl.vio_p, fl.vio_v, fl.vio_a, fl.count, fl.age_sum, X, ok=ok
    )


# ------------------------------------------------------------------ eq:lambda, eq:lambdat


def test_lambda_follows_lambda_e_at_exactly_rate_q_and_stops_at_it():
    rng = np.random.default_rng(4)
    q = 0.7
    lam = 1.0
    target = 0.2
    for k in range(400):
        if k % 50 == 0:
            target = float(rng.uniform(0, 1))
        dt = float(rng.uniform(0.01, 0.2))
        new = swarmfly.lambda_step(lam, target, q, dt)
        gap = target - lam
        if abs(gap) > q * dt:
            assert new - lam == pytest.approx(math.copysign(q * dt, gap), abs=1e-15)
        else:
            assert new == target  # lands on lambda_e and stays
        lam = new
    # once there it does not move
    assert swarmfly.lambda_step(target, target, q, 0.1) == target


@pytest.mark.parametrize("prior", [1.0, 1e4])
def test_lambda_e_is_eq_lambdat_at_the_reported_t_a_whatever_the_prior(prior):
    # t_A had been floored at 1e-3 of the prior: a prior of 1e4 s pinned it at 10 s for good,
    # and with tracks of 2 s lambda_e read 0.16 against eq:lambdat's 0.81.
    f = swarmfly.AdaptiveFusion(swarmfly.AdaptiveFusionParams(initial_age_average=prior))
    for _ in range(6000):  # 10 min of frames: 180 of 200 features, mean age 2 s
        s = f.step(0.1, np.zeros(2), np.zeros(2), np.zeros(2), 180, 360.0, np.zeros(6))
    assert s.t_A == pytest.approx(2.0, rel=1e-3)
    # eq:lambdat: (c_f / C_f) * sum t_i / (C_f t_A)
    assert s.lam_e == pytest.approx(180 / 200 * 360.0 / (200 * s.t_A), rel=1e-12)


def test_lambda_never_leaves_the_unit_interval():
    rng = np.random.default_rng(5)
    lam = 0.5
    for _ in range(500):
        lam = swarmfly.lambda_step(lam, float(rng.uniform(-3, 4)), 2.0, float(rng.uniform(0, 1)))
        assert 0.0 <= lam <= 1.0
    # through the fusion: ages far above t_A make eq:lambdat exceed 1; it is clipped
    f = swarmfly.AdaptiveFusion(FUSION_PARAMS.replace(initial_lambda=0.0, age_average_time=1e6))
    for k in range(100):
        s = f.step(0.1, [0, 0], [0, 0], [0, 0], 200, 200 * 50.0, np.zeros(6))
        assert 0.0 <= s.lam <= 1.0 and s.lam_e == 1.0
        if k > 0:
            assert s.lam == pytest.approx(min(1.0, 0.05 * k), abs=1e-12)


def test_lambdat_hand_computed_cases():
    # (c_f / C_f) * (sum t_i / (t_A C_f))
    assert swarmfly.lambda_estimate(200, 200, 400.0, 2.0) == pytest.approx(1.0)
    assert swarmfly.lambda_estimate(100, 200, 150.0, 1.5) == pytest.approx(0.5 * 0.5)
    assert swarmfly.lambda_estimate(50, 200, 25.0, 2.0) == pytest.approx(0.25 * 0.0625)
    assert swarmfly.lambda_estimate(0, 200, 0.0, 2.0) == 0.0
    ages = np.array([0.5, 1.0, 1.5, 3.0])  # four features, sum 6 s
    assert swarmfly.lambda_estimate(4, 10, ages.sum(), 1.2) == pytest.approx(4 * 6.0 / (1.2 * 100))
    assert ref.lambda_e(4, 10, ages, 1.2) == pytest.approx(0.2)
    # the fusion computes the same with its running t_A (plain mean over frames)
    p = FUSION_PARAMS.replace(age_average_time=math.inf, initial_age_average=2.0)
    f = swarmfly.AdaptiveFusion(p)
    s = f.step(0.0, [0, 0], [0, 0], [0, 0], 100, 100 * 1.0, np.zeros(6))
    # t_A = mean(prior 2.0, 1.0) = 1.5 -> 0.5 * (100 / (1.5 * 200))
    assert s.t_A == pytest.approx(1.5)
    assert s.lam_e == pytest.approx(0.5 * 100 / 300)


# ------------------------------------------------------------------ C++ == NumPy reference


def test_fusion_equations_match_the_numpy_reference_to_1e9():
    fl = simulate(7, failure=(15.0, 25.0))
    X, _ = run_enhanced(fl)
    dt = np.full(len(X), DT_FRAME)
    dt[0] = 0.0
    dt[100:110] = np.random.default_rng(1).uniform(0.0, 0.3, 10)  # variable dt
    ok = fl.count >= 5
    ok[300:305] = False
    vio_p = fl.vio_p.copy()
    vio_p[~ok] = np.nan  # a failed VIO may output NaN: not used
    replays = []
    for params in (FUSION_PARAMS, FUSION_PARAMS.replace(age_average_time=math.inf)):
        got = swarmfly.fuse_replay(
            params, dt, vio_p, fl.vio_v, fl.vio_a, fl.count, fl.age_sum, X, ok=ok
        )
        want = ref.fuse_reference(
            params, dt, vio_p, fl.vio_v, fl.vio_a, fl.count, fl.age_sum, ok, X
        )
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-9)
        assert np.all(np.isfinite(got.p))
        replays.append(got)
    # the per-step class gives the replay's numbers
    f = swarmfly.AdaptiveFusion(FUSION_PARAMS)
    for k in range(len(X)):
        s = f.step(
            dt[k], vio_p[k], fl.vio_v[k], fl.vio_a[k], fl.count[k], fl.age_sum[k], X[k], ok=ok[k]
        )
    np.testing.assert_allclose(s.p, replays[0].p[-1], rtol=0, atol=1e-12)
    assert s.lam == replays[0].lam[-1]


def test_focal_filter_matches_the_numpy_reference_to_1e9():
    fl = simulate(8)
    log = event_log(fl)
    n = 1200
    sub = swarmfly.MrseEventLog(
        t=log.t[:n],
        kind=log.kind[:n],
        z=log.z[:n],
        R=log.R[:n],
        ids=log.ids[:n],
        nb_p=log.nb_p[:n],
        nb_p_cov=np.tile(np.eye(2) * 0.01, (n, 1, 1)),
        nb_v=log.nb_v[:n],
        nb_v_cov=log.nb_v_cov[:n],
    )
    for vfa in (True, False):
        params = MRSE_PARAMS.replace(velocity_from_acceleration=vfa, gate_probability=0.999)
        res = swarmfly.replay_mrse(params, sub)
        f = ref.ReferenceEnhancedMrse(params)
        i = 0
        while i < n:
            kd = sub.kind[i]
            if kd == 0:
                f.predict(sub.t[i], sub.z[i])
                j = i + 1
            elif kd == 2:
                f.update(sub.t[i], 0, 1, sub.z[i], sub.R[i])
                j = i + 1
            else:
                j = i
                while j < n and sub.kind[j] == 4 and sub.t[j] == sub.t[i]:
                    j += 1
                zU, RU = ref.self_position(sub.nb_p[i:j], sub.nb_p_cov[i:j], sub.z[i:j], sub.R[i:j])
                f.update(sub.t[i], 1, 0, zU, RU)
            np.testing.assert_allclose(res.state[j - 1], f.x, rtol=0, atol=1e-9)
            np.testing.assert_allclose(res.covariance[j - 1], f.P, rtol=0, atol=1e-9)
            i = j
    A = swarmfly._core.focal_transition(0.05, 0.3, True)
    np.testing.assert_allclose(A, ref.A_focal(0.05, 0.3), atol=1e-15)
    np.testing.assert_allclose(swarmfly._core.focal_input(0.05, 0.3), ref.B_focal(0.05, 0.3))


def test_per_step_methods_equal_the_replay():
    fl = simulate(9)
    log = event_log(fl)
    n = 700
    res = swarmfly.replay_mrse(MRSE_PARAMS, log)
    f = swarmfly.EnhancedMrse(MRSE_PARAMS)
    i = 0
    while i < n:
        if log.kind[i] == 0:
            f.predict(log.t[i], v_d=log.z[i])
            j = i + 1
        elif log.kind[i] == 2:
            f.update_acceleration(log.t[i], log.z[i], log.R[i])
            j = i + 1
        else:
            j = i
            while log.kind[j] == 4 and log.t[j] == log.t[i]:
                j += 1
            u = f.update_neighbours(log.t[i], log.z[i:j], log.R[i:j], p=log.nb_p[i:j])
            assert u.status == swarmfly.MrseStatus.APPLIED
        i = j
    np.testing.assert_allclose(f.state, res.state[n - 1], atol=1e-12)
    np.testing.assert_allclose(f.covariance, res.covariance[n - 1], atol=1e-12)


# ------------------------------------------------------------------ flights


def test_self_position_error_stays_bounded_over_200m_at_5mps():
    fl = simulate(11)
    X, _ = run_enhanced(fl)
    err = np.linalg.norm(X[:, :2] - fl.p[fl.frame_idx], axis=1)
    flown = float(np.sum(np.linalg.norm(np.diff(fl.p, axis=0), axis=1)))
    print(
        f"\nenhanced MRSE, {flown:.0f} m at {V_CRUISE} m/s: position error max {err.max():.3f} m, "
        f"final {err[-1]:.3f} m, mean {err.mean():.3f} m (bound {ERROR_BOUND} m)"
    )
    assert flown > 195.0
    assert err.max() < ERROR_BOUND
    # no drift: the last quarter is not worse than the first quarter after the ramp-up
    q = len(err) // 4
    assert err[-q:].mean() < 2.0 * err[40 : 40 + q].mean() + 0.05


def _model_truth_flight(seed: int, q: np.ndarray) -> tuple[Flight, np.ndarray]:
    """The flight's inputs and sensors, but the focal truth drawn from eq:focal_model
    itself with process noise diag(q) dt: the case where every noise parameter matches."""
    fl = simulate(seed)
    rng = np.random.default_rng(1000 + seed)
    per = round(DT_FRAME / DT_IMU)
    A = ref.A_focal(DT_IMU, TAU)
    B = ref.B_focal(DT_IMU, TAU)
    m = len(fl.t_imu)
    Bu = (B @ fl.v_d[np.minimum(np.arange(m - 1) // per, len(fl.v_d) - 1)].T).T
    w = rng.normal(size=(m - 1, 6)) * np.sqrt(q * DT_IMU)
    xs = np.zeros((m, 6))
    for i in range(1, m):
        xs[i] = A @ xs[i - 1] + Bu[i - 1] + w[i - 1]
    fl.p, fl.v, fl.a = xs[:, :2], xs[:, 2:4], xs[:, 4:6]
    fl.imu = fl.a + rng.normal(0, SIGMA_IMU, fl.a.shape)
    rel = fl.nb_p - fl.p[fl.frame_idx][:, None, :]
    fl.R = _uvdar_cov(rel)
    L = np.linalg.cholesky(fl.R)
    fl.z = rel + np.einsum("kiab,kib->kia", L, rng.normal(size=rel.shape))
    return fl, xs


def test_nees_is_consistent_when_the_noise_parameters_match():
    q = np.array([1e-3, 1e-3, 0.01, 0.01, 0.05, 0.05])
    x0_cov = np.full(6, 1e-8)
    params = MRSE_PARAMS.replace(process_noise=q, initial_covariance=x0_cov)
    runs = 12
    nees = []
    for seed in range(runs):
        fl, xs = _model_truth_flight(seed, q)
        X, P = run_enhanced(fl, params)
        e = X - xs[fl.frame_idx]
        nees.append(np.einsum("ki,kij,kj->k", e, np.linalg.inv(P), e))
    anees = np.mean(nees, axis=0)[1:]  # average over runs at every frame; 6-dof state
    lo, hi = (
        _chi2_quantile(0.025, 6 * runs) / runs,
        _chi2_quantile(0.975, 6 * runs) / runs,
    )
    inside = float(np.mean((anees > lo) & (anees < hi)))
    print(
        f"\nNEES (6 dof, {runs} runs): mean {anees.mean():.2f}, "
        f"{100 * inside:.0f}% of frames in the 95% interval [{lo:.2f}, {hi:.2f}]"
    )
    assert 5.4 < anees.mean() < 6.6
    assert inside > 0.85


def _chi2_quantile(p: float, k: int) -> float:
    from scipy.stats import chi2

    return float(chi2.ppf(p, k))


@pytest.mark.parametrize("vio_declares_failure", [False, True])
def test_vio_failure_lambda_falls_fused_stays_bounded_vio_drifts(vio_declares_failure):
    fail = (15.0, 25.0)
    fl = simulate(12, failure=fail)
    X, _ = run_enhanced(fl)
    ok = fl.count >= 5 if vio_declares_failure else None
    out = run_fusion(fl, X, ok)
    t = fl.t_imu[fl.frame_idx]
    p_true = fl.p[fl.frame_idx]
    e_fused = np.linalg.norm(out.p - p_true, axis=1)
    e_vio = np.linalg.norm(fl.vio_p - p_true, axis=1)
    before = (t > 10.0) & (t < fail[0])
    during = (t > fail[0] + 3.0) & (t < fail[1])
    after = t > fail[1] + 12.0
    print(
        f"\nVIO failure {fail} s (declared: {vio_declares_failure}): lambda before "
        f"{out.lam[before].mean():.2f}, min {out.lam.min():.2f}, end {out.lam[-1]:.2f}; "
        f"fused error max {e_fused.max():.2f} m, final {e_fused[-1]:.2f} m; "
        f"VIO alone final {e_vio[-1]:.2f} m"
    )
    assert out.lam[before].min() > 0.5
    assert out.lam[during].max() == 0.0  # lambda_e = 0 pulls lambda down at rate q
    # it falls at exactly q while lambda_e = 0 (until it reaches 0)
    k0 = int(np.argmax(t >= fail[0]))
    drop = out.lam[k0 - 1] - out.lam[k0 : k0 + 5]
    np.testing.assert_allclose(drop, 0.5 * DT_FRAME * np.arange(1, 6), atol=1e-12)
    assert out.lam[after].min() > 0.5  # recovered
    assert e_fused.max() < ERROR_BOUND
    assert e_vio[-1] > ERROR_BOUND


def test_enhanced_position_error_grows_less_than_velocity_only_mrse():
    rows = []
    for seed in range(5):
        fl = simulate(20 + seed)
        log = event_log(fl)
        tru = truth_states(fl)
        X, _ = frame_states(log, swarmfly.replay_mrse(MRSE_PARAMS, log), fl)
        Xv, _ = frame_states(log, swarmfly.replay_mrse(VEL_PARAMS, log), fl)
        rows.append(
            [
                np.linalg.norm(X[-1, :2] - tru[-1, :2]),
                np.linalg.norm(Xv[-1, :2] - tru[-1, :2]),
                np.linalg.norm(X[:, 2:4] - tru[:, 2:4], axis=1).mean(),
                np.linalg.norm(Xv[:, 2:4] - tru[:, 2:4], axis=1).mean(),
            ]
        )
    r = np.array(rows)
    print(
        f"\n200 m at 5 m/s, 5 seeds: final position error enhanced {r[:, 0].mean():.2f} m "
        f"vs velocity-only {r[:, 1].mean():.2f} m; mean velocity error enhanced "
        f"{r[:, 2].mean():.3f} m/s vs velocity-only {r[:, 3].mean():.3f} m/s"
    )
    assert r[:, 0].mean() < r[:, 1].mean()
    assert np.sum(r[:, 0] < r[:, 1]) >= 4


# ------------------------------------------------------------------ bad input


def test_bad_input_raises_value_error_naming_the_field():
    f = swarmfly.EnhancedMrse(MRSE_PARAMS)
    f.predict(1.0, [1.0, 0.0])
    with pytest.raises(ValueError, match=r"^t: must not go back"):
        f.predict(0.5)  # negative dt
    with pytest.raises(ValueError, match=r"^z: "):
        f.update_position(2.0, [np.nan, 0.0], np.eye(2))
    with pytest.raises(ValueError, match=r"^R: "):
        f.update_acceleration(2.0, [0.0, 0.0], -np.eye(2))
    with pytest.raises(ValueError, match=r"^v_d: "):
        f.predict(2.0, [np.inf, 0.0])
    with pytest.raises(ValueError, match=r"^tau: "):
        swarmfly.EnhancedMrseParams(tau=0.0)
    with pytest.raises(ValueError, match=r"^C_f: "):
        swarmfly.lambda_estimate(10, 0, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"^age_sum: "):
        swarmfly.lambda_estimate(10, 200, -1.0, 1.0)
    with pytest.raises(ValueError, match=r"^c_f: "):
        swarmfly.lambda_estimate(np.nan, 200, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"^max_features: "):
        swarmfly.AdaptiveFusionParams(max_features=0)
    with pytest.raises(ValueError, match=r"^dt: "):
        swarmfly.lambda_step(0.5, 0.5, 1.0, -0.1)
    fu = swarmfly.AdaptiveFusion(FUSION_PARAMS)
    with pytest.raises(ValueError, match=r"^dt: "):
        fu.step(-0.1, [0, 0], [0, 0], [0, 0], 10, 1.0, np.zeros(6))
    with pytest.raises(ValueError, match=r"^age_sum: "):
        fu.step(0.1, [0, 0], [0, 0], [0, 0], 10, -1.0, np.zeros(6))
    with pytest.raises(ValueError, match=r"^vio_p: "):
        fu.step(0.1, [np.nan, 0], [0, 0], [0, 0], 10, 1.0, np.zeros(6))
    with pytest.raises(ValueError, match=r"^count: must be an integer in \[0, 200\]"):
        fu.step(0.1, [0, 0], [0, 0], [0, 0], 201, 1.0, np.zeros(6))
    with pytest.raises(ValueError, match=r"^count: "):
        swarmfly.fuse_replay(
            FUSION_PARAMS, [0.0], [[0, 0]], [[0, 0]], [[0, 0]], [-1], [0.0], np.zeros((1, 6))
        )
    with pytest.raises(ValueError, match=r"^z: must have shape"):
        f.update_neighbours(
            2.0, np.zeros((2, 3)), np.tile(np.eye(2), (2, 1, 1)), p=np.zeros((2, 2))
        )
    with pytest.raises(ValueError, match=r"^t: must be non-decreasing"):
        swarmfly.MrseEventLog(t=[1.0, 0.5], kind=[0, 0], z=np.zeros((2, 2)), R=np.zeros((2, 2, 2)))
    emptied = swarmfly.MrseEventLog(t=[0.0], kind=[0], z=np.zeros((1, 2)), R=[np.eye(2)])
    emptied.nb_v_cov = None  # after __post_init__ filled it (had been pybind11's TypeError)
    with pytest.raises(ValueError, match=r"^log.nb_v_cov: is None"):
        swarmfly.replay_mrse(swarmfly.EnhancedMrseParams(), emptied)
    with pytest.raises(KeyError, match="tau_x"):
        swarmfly._validate.dataclass_from_dict(swarmfly.EnhancedMrseParams, {"tau_x": 1.0})
    # A log's neighbour rows are checked as update_neighbours checks them, by log row (they
    # failed inside the replay as "z: must be finite" or "obs.p_cov: must be symmetric").
    K = swarmfly.MrseEventKind
    rows = dict(t=[0.0, 0.1], kind=[K.INPUT, K.NEIGHBOUR], z=[[0, 0], [1, 0]], R=[np.eye(2)] * 2)
    skew = np.array([np.eye(2), [[1.0, 0.5], [0.0, 1.0]]])
    with pytest.raises(ValueError, match=r"^nb_p_cov: .*row 1"):
        swarmfly.MrseEventLog(**rows, nb_p_cov=skew)
    with pytest.raises(ValueError, match=r"^nb_v_cov: must be finite and at most 1e150"):
        swarmfly.MrseEventLog(**rows, nb_v_cov=np.array([np.eye(2), np.eye(2) * 1e200]))
    with pytest.raises(ValueError, match=r"^nb_p: must be finite and at most 1e150"):
        swarmfly.MrseEventLog(**rows, nb_p=[[0.0, 0.0], [1e200, 0.0]])
    # The input row is not a neighbour row: what it holds there is not read.
    assert len(swarmfly.MrseEventLog(**rows, nb_p_cov=skew[::-1])) == 2


def test_consistent_first_order_variant_beats_the_papers_A_on_a_first_order_truth():
    """eq:focal_model's A adds dt * a to the velocity on top of the first-order response,
    so a true first-order response is tracked with a lag in velocity; zeroing A[2, 4] and
    A[3, 5] (velocity_from_acceleration=False) removes it. Figures printed for docs."""
    rows = []
    for seed in range(3):
        fl = simulate(30 + seed)
        tru = truth_states(fl)
        row = []
        for vfa in (True, False):
            X, P = run_enhanced(fl, MRSE_PARAMS.replace(velocity_from_acceleration=vfa))
            e = (X - tru)[20:]
            Pk = P[20:]
            row += [
                np.linalg.norm(e[:, 2:4], axis=1).mean(),
                np.einsum("ki,kij,kj->k", e[:, :2], np.linalg.inv(Pk[:, :2, :2]), e[:, :2]).mean(),
                np.einsum("ki,kij,kj->k", e, np.linalg.inv(Pk), e).mean(),
            ]
        rows.append(row)
    r = np.array(rows).mean(axis=0)
    print(
        f"\nfirst-order truth, 3 seeds: paper A: velocity error {r[0]:.3f} m/s, NEES pos "
        f"{r[1]:.2f} (2 dof), full {r[2]:.2f} (6 dof); consistent variant: {r[3]:.3f} m/s, "
        f"{r[4]:.2f}, {r[5]:.2f}"
    )
    assert r[3] < 0.5 * r[0]


def test_update_neighbours_requires_what_each_filter_uses():
    z, R = np.array([[13.0, 0.0]]), np.eye(2)[None]
    with pytest.raises(ValueError, match=r"^p: "):
        swarmfly.EnhancedMrse().update_neighbours(0.1, z, R)
    with pytest.raises(ValueError, match=r"^v: "):
        swarmfly.VelocityMrse().update_neighbours(0.1, z, R)
    u = swarmfly.EnhancedMrse().update_neighbours(0.1, z, R, p=[[13.0, 0.0]])
    assert u.status == swarmfly.MrseStatus.APPLIED
    m = swarmfly.self_position_from_neighbours([[13.0, 1.0]], z, R)
    np.testing.assert_allclose(m.z, [0.0, 1.0])
    assert swarmfly.self_position_from_neighbours(np.zeros((0, 2)), np.zeros((0, 2)), []) is None


def test_x_u_of_tiny_covariances_is_not_the_origin():
    # Each R = 2e-154 I passes the determinant check, but their summed information's
    # determinant overflowed and its inverse was 0: x^U = (0, 0) with R_U = 0.
    p = np.array([[10.0, 0.0], [0.0, 10.0], [-10.0, 0.0]])
    z = p - [1.0, 2.0]
    R = np.array([np.eye(2) * 2e-154] * 3)
    m = swarmfly.self_position_from_neighbours(p, z, R)
    np.testing.assert_allclose(m.z, [1.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(m.R, np.eye(2) * 2e-154 / 3, rtol=1e-12)


def test_self_position_sigma_is_set_by_the_lateral_uvdar_noise():
    """The bound's premise: x^U's per-axis sigma <= the 13 m lateral sigma 0.156 m, and
    its error over the flight is consistent with its covariance (2-dof NEES ~ 2)."""
    fl = simulate(11)
    sig, nees = [], []
    for k in range(1, len(fl.v_d)):
        m = swarmfly.self_position_from_neighbours(fl.nb_p[k], fl.z[k], fl.R[k])
        e = m.z - fl.p[fl.frame_idx[k]]
        sig.append(np.sqrt(np.diag(m.R)).max())
        nees.append(e @ np.linalg.solve(m.R, e))
    print(f"\nx^U: per-axis sigma max {max(sig):.3f} m, NEES mean {np.mean(nees):.2f}")
    assert max(sig) < 0.012 * 13.0 + 1e-3
    assert 1.7 < np.mean(nees) < 2.3


# ---------------------------------------------------------------- input checks (probe defects)


@pytest.mark.parametrize("cls", [swarmfly.EnhancedMrse, swarmfly.VelocityMrse])
def test_reset_rejects_a_P0_that_is_not_a_covariance(cls):
    """reset checked only that P0 is finite: with P0 = -I a position update was APPLIED
    with NIS = -63.6, and a non-symmetric P0 was averaged silently. The C++ reset now
    requires symmetric PSD (so C++ callers are protected too); a rejected reset keeps the
    filter's state, and singular PSD matrices (an exactly known state) still pass."""
    m = cls()
    P_before = m.covariance.copy()
    want = r"^P0: must be symmetric positive semi-definite, got "
    with pytest.raises(ValueError, match=want + r"smallest eigenvalue -1"):
        m.reset(0.0, np.zeros(6), -np.eye(6))
    nonsym = np.eye(6)
    nonsym[0, 1] = 5.0
    with pytest.raises(ValueError, match=want + r"entries \(0, 1\) = 5"):
        m.reset(0.0, np.zeros(6), nonsym)
    indefinite = np.eye(6)  # positive diagonal, eigenvalues 1 +- 2
    indefinite[2, 3] = indefinite[3, 2] = 2.0
    with pytest.raises(ValueError, match=want + r"smallest eigenvalue"):
        m.reset(0.0, np.zeros(6), indefinite)
    np.testing.assert_array_equal(m.covariance, P_before)
    u = np.array([1.0, 2.0, 0.0, -1.0, 0.5, 3.0])
    m.reset(0.0, np.zeros(6), np.outer(u, u))  # rank one: accepted as given
    np.testing.assert_array_equal(m.covariance, np.outer(u, u))
    m.reset(0.0, np.zeros(6), np.zeros((6, 6)))


def test_fusion_count_is_range_checked_before_the_int32_cast():
    """fuse_replay cast count to int32 before checking it: 2**32 + 5 ran as 5 and 2**31
    was reported as the wrapped -2147483648; step(count=2**40) gave a raw pybind
    TypeError. Both now check 0 <= count <= C_f on the caller's exact integer."""
    args = ([0.1], [[0, 0]], [[0, 0]], [[0, 0]])
    for big in (2**32 + 5, 2**31):
        with pytest.raises(ValueError, match=rf"^count: must lie in \[0, 200\].*got {big}"):
            swarmfly.fuse_replay(FUSION_PARAMS, *args, [big], [1.0], np.zeros((1, 6)))
    with pytest.raises(ValueError, match=r"^count: .*got 1e\+30"):
        swarmfly.fuse_replay(FUSION_PARAMS, *args, [1e30], [1.0], np.zeros((1, 6)))
    fu = swarmfly.AdaptiveFusion(FUSION_PARAMS)
    with pytest.raises(
        ValueError, match=r"^count: must be an integer in \[0, 200\].*1099511627776"
    ):
        fu.step(0.1, [0, 0], [0, 0], [0, 0], 2**40, 1.0, np.zeros(6))
    # The bound C_f itself is valid, on both paths, and gives lambda_e = age_sum / (t_A C_f).
    out = swarmfly.fuse_replay(FUSION_PARAMS, *args, [C_F], [C_F * 1.0], np.zeros((1, 6)))
    assert out.lam_e[0] == pytest.approx(1.0 * C_F / (FUSION_PARAMS.initial_age_average * C_F))
    assert fu.step(0.1, [0, 0], [0, 0], [0, 0], C_F, 1.0, np.zeros(6)).lam_e == pytest.approx(
        1.0 / (FUSION_PARAMS.initial_age_average * C_F)
    )


@pytest.mark.parametrize("ok", ["False", "", 0, 1, None, np.array([True])])
def test_fusion_ok_must_be_a_bool(ok):
    """step(ok="False") ran with VIO declared healthy (bool("False") is True)."""
    fu = swarmfly.AdaptiveFusion(FUSION_PARAMS)
    with pytest.raises(ValueError, match=r"^ok: must be a bool, got "):
        fu.step(0.1, [0, 0], [0, 0], [0, 0], 10, 1.0, np.zeros(6), ok=ok)
    assert fu.step(0.1, [0, 0], [0, 0], [0, 0], 10, 1.0, np.zeros(6), ok=np.bool_(False)).lam_e == 0


def test_mrse_params_flag_must_be_a_bool():
    with pytest.raises(ValueError, match=r"^velocity_from_acceleration: must be a bool"):
        swarmfly.EnhancedMrseParams(velocity_from_acceleration="no")


@pytest.mark.parametrize("t0", [np.nan, -1.0, "0"])
def test_a_bad_initial_stamp_names_t0(t0):
    # the message used to name ``t``, a parameter none of these calls has
    for cls in (swarmfly.EnhancedMrse, swarmfly.VelocityMrse):
        with pytest.raises(ValueError, match=r"^t0: "):
            cls(t0=t0)
        with pytest.raises(ValueError, match=r"^t0: "):
            cls().reset(t0, np.zeros(6), np.eye(6))
    K = swarmfly.MrseEventKind
    log = swarmfly.MrseEventLog(t=[0.1], kind=[K.INPUT], z=[[1.0, 0.0]], R=[np.eye(2)])
    with pytest.raises(ValueError, match=r"^t0: "):
        swarmfly.replay_mrse(swarmfly.EnhancedMrseParams(), log, t0=t0)


def test_lambda_estimate_refuses_more_features_than_C_f():
    # eq:lambdat has 0 <= c_f <= C_f (AdaptiveFusion.step refuses count > C_f); a larger
    # count gave a plausible lambda_e (300 of 200 features: 0.075) instead of an error
    with pytest.raises(ValueError, match=r"^c_f: must be <= C_f = 200"):
        swarmfly.lambda_estimate(300, 200, 10.0, 1.0)
    assert swarmfly.lambda_estimate(200, 200, 400.0, 2.0) == pytest.approx(1.0)  # the bound


def test_the_mrse_and_the_fusion_bound_their_vectors_as_the_rest_of_the_core_does():
    # Beyond 1e150 a squared norm overflows; the bank, the law and the stack refused such
    # inputs but the MRSE and the fusion took them (two VIO steps of +-1.7e308 gave p = -inf,
    # an ungated MRSE update of 1e300 was APPLIED with NIS inf).
    big = 1e300
    m = swarmfly.EnhancedMrse()
    calls = [
        ("z", lambda: m.update_position(0.1, [big, 0.0], np.eye(2))),
        ("a", lambda: m.update_acceleration(0.1, [0.0, big], np.eye(2))),
        ("v_d", lambda: m.predict(0.1, [big, 0.0])),
        ("v_d", lambda: m.set_input([big, 0.0])),
        ("x0", lambda: m.reset(0.0, np.full(6, big), np.eye(6))),
        ("vio_p", lambda: swarmfly.AdaptiveFusion().step(0.1, [big, 0], [0, 0], [0, 0], 100, 1.0, np.zeros(6))),
        ("mrse_state", lambda: swarmfly.AdaptiveFusion().step(0.1, [0, 0], [0, 0], [0, 0], 100, 1.0, np.full(6, big))),
    ]  # fmt: skip
    for name, call in calls:
        with pytest.raises(ValueError, match=rf"^{name}: must be finite and at most 1e150"):
            call()
    assert np.all(m.state == 0.0)  # nothing was applied
    # the core's own checks, reached without the wrappers
    core = swarmfly._core
    raw = core.EnhancedMrse(swarmfly.EnhancedMrseParams().to_core(), 0.0, np.zeros(6))
    with pytest.raises(ValueError, match=r"^z: must be finite and at most 1e150"):
        raw.update_position(0.1, np.array([big, 0.0]), np.eye(2))
    fusion = core.AdaptiveFusion(swarmfly.AdaptiveFusionParams().to_core())
    with pytest.raises(ValueError, match=r"^vio\.p: must be finite and at most 1e150"):
        fusion.step(
            0.1, np.array([big, 0.0]), np.zeros(2), np.zeros(2), 100, 1.0, True, np.zeros(6)
        )
    with pytest.raises(ValueError, match=r"^mrse: must be finite and at most 1e150"):
        fusion.step(0.1, np.zeros(2), np.zeros(2), np.zeros(2), 100, 1.0, True, np.full(6, big))
    # 1e150 itself is taken, and fused as eq:fusion says, without overflow: the first
    # output is the VIO position, each next one adds lambda times the VIO increment (the
    # MRSE's increment is 0 here), with the lambda the step reports
    f = swarmfly.AdaptiveFusion()
    vio_x = [1e150, 1e150, -1e150, 1e150]
    o = f.step(0.1, [vio_x[0], 0], [0, 0], [0, 0], 100, 1.0, np.zeros(6))
    assert o.p.tolist() == [1e150, 0.0]
    expected = 1e150
    for k in range(1, len(vio_x)):
        o = f.step(0.1 * (k + 1), [vio_x[k], 0], [0, 0], [0, 0], 100, 1.0, np.zeros(6))
        expected += o.lam * (vio_x[k] - vio_x[k - 1])
        assert np.all(np.isfinite(o.p)) and o.p[0] == pytest.approx(expected, rel=1e-12), k
