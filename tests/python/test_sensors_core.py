"""The C++ sensor suite (``cpp/src/sensors.cpp``) against the NumPy reference models.

Noise and losses off, the C++ UVDAR rows are the reference rows exactly; noise on, the
per-regime errors, rates and claimed covariances match the model; IMU, VIO, comm and
target sensor statistics match the NumPy classes over many agents.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmfly import _core
from swarmfly import metrics as M
from swarmfly.sim.sensors import (
    CommParams,
    ImuParams,
    TargetSensorParams,
    Uvdar,
    UvdarParams,
    Vio,
    VioParams,
    core_params,
    uvdar_rows,
)

V_MAX = 8.0


def _suite(B, N, seed=0, uvdar=None, imu=None, vio=None, comm=None, target=None):
    p = core_params(
        uvdar or UvdarParams(),
        imu or ImuParams(),
        vio or VioParams(),
        comm or CommParams(),
        target or TargetSensorParams(),
        V_MAX,
    )
    return _core.SensorSuite(B, N, p, [seed * 6 + k for k in range(6)])


class Kinematics:
    """Random-walk truth of B x N agents (speed <= V_MAX, turning headings)."""

    def __init__(self, B, N, span, rng):
        self.rng = rng
        self.p = rng.uniform(0, span, (B, N, 2))
        self.v = rng.uniform(-5, 5, (B, N, 2))
        self.h = rng.uniform(-math.pi, math.pi, (B, N))
        self.p_prev, self.h_prev = self.p.copy(), self.h.copy()
        self.acc = np.zeros((B, N, 2))
        self.t = 0.0

    def step(self, dt):
        self.p_prev, self.h_prev = self.p.copy(), self.h.copy()
        v_new = self.v + self.rng.normal(0, 1.0, self.v.shape)
        speed = np.linalg.norm(v_new, axis=-1, keepdims=True)
        v_new *= np.minimum(1.0, 0.95 * V_MAX / np.maximum(speed, 1e-9))
        self.acc = (v_new - self.v) / dt
        self.v = v_new
        self.p = self.p + self.v * dt
        self.h = (self.h + self.rng.uniform(-0.6, 0.6, self.h.shape) + math.pi) % (
            2 * math.pi
        ) - math.pi
        self.t += dt

    def sense(self, suite, dt, v_send=None, target_p=None):
        vs = np.zeros_like(self.v) if v_send is None else v_send
        return suite.sense(
            self.t - dt,
            self.t,
            self.p,
            self.p_prev,
            self.v,
            self.h,
            self.h_prev,
            self.acc,
            vs,
            target_p,
        )


# ----------------------------------------------------------------------------- UVDAR
#: noise and random losses off: every pair in FOV and range gives its true relative position
QUIET = UvdarParams(
    p_marker_miss=0.0,
    p_dropout=0.0,
    p_false=0.0,
    p_three_markers=1.0,
    radial_rel_3=1e-13,
    lateral_rel_3=1e-13,
)


@pytest.mark.parametrize(("B", "N", "dt", "span"), [(3, 6, 0.1, 40.0), (2, 90, 0.25, 150.0)])
def test_noise_free_rows_equal_the_numpy_reference(B, N, dt, span):
    suite = _suite(B, N, seed=1, uvdar=QUIET)
    ref = Uvdar(QUIET, np.random.default_rng(0))
    phase = suite.uvdar_phase
    kin = Kinematics(B, N, span, np.random.default_rng(2))
    total = 0
    for _ in range(12):
        kin.step(dt)
        got = kin.sense(suite, dt)
        want = uvdar_rows(
            ref, phase, kin.p_prev, kin.p, kin.h_prev, kin.h, kin.t - dt, kin.t, V_MAX
        )
        for k in ("obs_world", "obs_observer", "obs_observed"):
            assert got[k].dtype == np.int32
            np.testing.assert_array_equal(got[k], want[k], err_msg=k)
        np.testing.assert_allclose(got["obs_t"], want["obs_t"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["obs_z"], want["obs_z"], rtol=0, atol=1e-9)
        total += got["obs_world"].shape[0]
    assert total > 20 * B * 12  # many pairs seen, and (with 40 deg blind spots) not all


def test_blind_spot_and_range_in_the_rows():
    suite = _suite(1, 200, seed=3, uvdar=UvdarParams(p_false=0.0))
    kin = Kinematics(1, 200, 120.0, np.random.default_rng(4))
    for _ in range(5):
        kin.step(0.1)
        f = kin.sense(suite, 0.1)
        z = f["obs_z"]
        d = np.hypot(z[:, 0], z[:, 1])
        # without false detections a row is a true pair: its true distance (interpolated
        # to the stamp) lies within the range and its true bearing outside the blind spot
        i, j = f["obs_observer"], f["obs_observed"]
        frac = (f["obs_t"] - (kin.t - 0.1)) / 0.1
        rel = (kin.p_prev[0, j] - kin.p_prev[0, i]) + frac[:, None] * (
            (kin.p[0, j] - kin.p_prev[0, j]) - (kin.p[0, i] - kin.p_prev[0, i])
        )
        dh = (kin.h[0, i] - kin.h_prev[0, i] + math.pi) % (2 * math.pi) - math.pi
        psi = kin.h_prev[0, i] + frac * dh
        off = (np.arctan2(rel[:, 1], rel[:, 0]) - psi + math.pi) % (2 * math.pi) - math.pi
        assert np.all(np.abs(off) <= math.radians(160) + 1e-9)
        assert np.all(np.hypot(rel[:, 0], rel[:, 1]) <= 30.0 + 1e-9)
        assert np.all(d >= 0.5 - 1e-12)


def _measure(params, n, rel, heading, seed=0):
    return _core.uvdar_measure(params, seed, np.tile(rel, (n, 1)), np.full(n, heading))


@pytest.mark.parametrize("impl", ["cpp", "numpy"])
@pytest.mark.parametrize("three", [True, False])
def test_regime_errors_and_claimed_covariance(three, impl):
    """The C++ suite's UVDAR and its NumPy reference model (contract C2) alike."""
    n, d = 40000, 20.0
    prm = UvdarParams(p_dropout=0, p_false=0, p_marker_miss=0, p_three_markers=float(three))
    bearing = np.random.default_rng(0).uniform(-2, 2, n)
    rel = d * np.stack([np.cos(bearing), np.sin(bearing)], axis=1)
    if impl == "cpp":
        vis, z, R = _core.uvdar_measure(prm.to_core(), 5, rel, bearing)
    else:
        vis, z, R = Uvdar(prm, np.random.default_rng(5)).measure(rel, bearing)
    assert vis.all()
    e = z - rel
    ur = rel / d
    radial = np.einsum("ij,ij->i", e, ur)
    lateral = ur[:, 0] * e[:, 1] - ur[:, 1] * e[:, 0]
    sr, sl = (0.10 * d, 0.012 * d) if three else (0.20 * d, 0.4)
    # sampling error of a std from 40000 draws: ~0.35 %; the lateral error is an angle, so
    # its displacement also scales with the measured distance (+2 % at 20 % radial sigma)
    assert np.std(radial) == pytest.approx(sr, rel=0.02)
    assert np.std(lateral) == pytest.approx(sl, rel=0.03)
    assert abs(np.mean(radial)) < 0.02 * sr
    np.testing.assert_array_equal(R[:, 0, 1], R[:, 1, 0])
    assert np.all(np.linalg.eigvalsh(R) > 0)
    dm = np.linalg.norm(z, axis=1)
    um = z / dm[:, None]
    lm = np.stack([-um[:, 1], um[:, 0]], axis=1)
    rr = np.einsum("ni,nij,nj->n", um, R, um)
    ll = np.einsum("ni,nij,nj->n", lm, R, lm)
    np.testing.assert_allclose(np.sqrt(rr), (0.10 if three else 0.20) * dm, rtol=1e-9)
    np.testing.assert_allclose(np.sqrt(ll), 0.012 * dm if three else 0.4, rtol=1e-9)
    if three:
        assert 1.9 < M.nees(e, R).mean() < 2.2


def test_detection_dropout_false_and_single_marker_rates():
    n = 40000
    # 2 markers each missed with 0.5: P(none) = 0.25, P(exactly one) = 0.5
    prm = UvdarParams(p_dropout=0, p_false=0, p_three_markers=0.0, p_marker_miss=0.5)
    vis, z, R = _measure(prm.to_core(), n, [20.0, 0.0], 0.0)
    se = math.sqrt(0.25 * 0.75 / n)
    assert abs(vis.mean() - 0.75) < 4 * se
    dist = np.linalg.norm(z[vis], axis=1)
    single = np.isclose(dist, 13.0)
    assert abs(single.mean() - 2 / 3) < 4 * math.sqrt(2 / 9 / vis.sum())
    um = z[vis][single] / 13.0
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", um, R[vis][single], um), 100.0)
    # 3 markers: detected unless all three are missed
    prm = UvdarParams(p_dropout=0, p_false=0, p_three_markers=1.0, p_marker_miss=0.5)
    vis, _, _ = _measure(prm.to_core(), n, [20.0, 0.0], 0.0)
    assert abs(vis.mean() - 0.875) < 4 * math.sqrt(0.875 * 0.125 / n)
    # dropouts
    prm = UvdarParams(p_dropout=0.2, p_false=0, p_marker_miss=0)
    vis, _, _ = _measure(prm.to_core(), n, [10.0, 0.0], 0.0)
    assert abs(vis.mean() - 0.8) < 4 * math.sqrt(0.16 / n)
    # false detections land anywhere in the field of view and range, even for a UAV in
    # the blind spot, and claim the 2-marker covariance
    prm = UvdarParams(p_dropout=0, p_false=0.1, p_marker_miss=0, p_three_markers=1.0)
    vis, z, R = _measure(prm.to_core(), n, [-10.0, 0.0], 0.0)
    assert abs(vis.mean() - 0.1) < 4 * math.sqrt(0.09 / n)
    zf = z[vis]
    dist = np.linalg.norm(zf, axis=1)
    assert dist.min() >= 0.5 and dist.max() <= 30.0
    assert dist.mean() == pytest.approx((0.5 + 30.0) / 2, abs=0.5)
    assert np.all(np.abs(np.arctan2(zf[:, 1], zf[:, 0])) <= math.radians(160) + 1e-9)
    um = zf / dist[:, None]
    np.testing.assert_allclose(
        np.einsum("ni,nij,nj->n", um, R[vis], um), (0.2 * dist) ** 2, rtol=1e-9
    )
    assert not np.isnan(z[~vis]).any()  # invisible rows are simply not reported


def test_heavy_tails_radial_bias_and_claim_scale():
    n = 40000
    base = {"p_dropout": 0, "p_false": 0, "p_marker_miss": 0, "p_three_markers": 1.0}
    g = _measure(UvdarParams(**base).to_core(), n, [10.0, 0.0], 0.0)[1][:, 0] - 10.0
    t = _measure(UvdarParams(**base, non_gaussian=True).to_core(), n, [10.0, 0.0], 0.0, 1)
    t = t[1][:, 0] - 10.0
    assert np.std(t) == pytest.approx(1.0, rel=0.06)  # t(3) scaled to sigma 0.10 d
    assert np.std(g) == pytest.approx(1.0, rel=0.02)

    def kurt(x):
        return np.mean((x - x.mean()) ** 4) / np.var(x) ** 2

    assert kurt(t) > kurt(g) + 2.0
    b = _measure(UvdarParams(**base, radial_bias_rel=0.1).to_core(), n, [10.0, 0.0], 0.0)[1]
    assert b[:, 0].mean() == pytest.approx(11.0, abs=4 * 1.0 / math.sqrt(n))
    _, z1, R1 = _measure(UvdarParams(**base).to_core(), 100, [10.0, 0.0], 0.0, 3)
    _, z3, R3 = _measure(UvdarParams(**base, claim_scale=3.0).to_core(), 100, [10.0, 0.0], 0.0, 3)
    np.testing.assert_array_equal(z1, z3)  # same draws, only the claim changes
    np.testing.assert_allclose(R3, 3.0 * R1, rtol=1e-12)


# ----------------------------------------------------------------------------- IMU / VIO
def test_imu_noise_and_bias_walk():
    N = 3000
    suite = _suite(1, N, imu=ImuParams(bias_initial_sigma=0.0, bias_random_walk=0.01))
    kin = Kinematics(1, N, 1e6, np.random.default_rng(0))  # nobody within UVDAR range
    first = None
    for _ in range(100):
        kin.step(0.1)
        f = kin.sense(suite, 0.1)
        if first is None:
            first = f["imu_acc"] - kin.acc
    # one sample of the period mean: sigma = density / sqrt(dt)
    assert np.std(first) == pytest.approx(0.08 / math.sqrt(0.1), rel=0.03)
    assert np.std(suite.imu_bias) == pytest.approx(0.01 * math.sqrt(10.0), rel=0.03)


def _fly(ground, speed=5.0, steps=600, n=200):
    """Per-agent time means (after 10 s) of count, mean track age and failure, C++ and NumPy."""
    suite = _suite(1, n, seed=7, vio=VioParams(ground=ground))
    ref = Vio(VioParams(ground=ground), 1, n, np.random.default_rng(7))
    v = np.zeros((1, n, 2))
    v[..., 0] = speed
    p = np.stack([np.arange(n) * 1000.0, np.zeros(n)], axis=1)[None]  # no UVDAR pairs
    h, acc, c, r = np.zeros((1, n)), np.zeros((1, n, 2)), [], []
    for k in range(steps):
        f = suite.sense(k * 0.1, (k + 1) * 0.1, p + v * 0.1, p, v, h, h, acc, v)
        o = ref.step(v * 0.1, v, acc, 0.1)
        p = p + v * 0.1
        if k >= 100:
            c.append((f["vio_count"][0], f["vio_age_sum"][0], f["vio_ok"][0], f["vio_p"][0]))
            r.append((o.count[0], o.age_sum[0], o.ok[0], o.p[0]))
    out = {}
    for name, rows in (("cpp", c), ("numpy", r)):
        cnt = np.array([x[0] for x in rows], dtype=float)
        age = np.array([x[1] for x in rows])
        ok = np.array([x[2] for x in rows])
        out[name] = {
            "count": cnt.mean(axis=0),
            "age": (age.sum(axis=0) / np.maximum(cnt.sum(axis=0), 1)),
            "fail": 1.0 - ok.mean(axis=0),
            "max": cnt.max(),
            "err": np.linalg.norm(rows[-1][3] - (p[0] - _start(n)), axis=-1),
        }
    return out


def _start(n):
    return np.stack([np.arange(n) * 1000.0, np.zeros(n)], axis=1)


def _same_mean(a, b, k=4.0):
    se = math.sqrt(a.var() / a.size + b.var() / b.size)
    return abs(a.mean() - b.mean()) <= k * se + 1e-9


@pytest.mark.parametrize("ground", ["textured", "grass", "featureless"])
def test_vio_feature_tracks_match_the_numpy_model(ground):
    res = _fly(ground)
    cpp, ref = res["cpp"], res["numpy"]
    assert cpp["max"] <= 200
    for key in ("count", "age", "fail"):
        assert _same_mean(cpp[key], ref[key]), (key, cpp[key].mean(), ref[key].mean())
    if ground == "textured":
        assert cpp["count"].mean() == pytest.approx(200, abs=2) and cpp["fail"].max() == 0
    if ground == "grass":  # mean track age ~ 1 / (v / footprint + texture loss)
        assert cpp["age"].mean() == pytest.approx(1.0 / (5.0 / 8.0 + 0.2), rel=0.15)
    if ground == "featureless":
        assert cpp["fail"].mean() > 0.05
    # drift: the position error of C++ and NumPy VIO have the same spread
    assert np.median(cpp["err"]) == pytest.approx(np.median(ref["err"]), rel=0.25)


# ----------------------------------------------------------------------------- comm / target
def test_comm_messages_carry_the_senders_estimate_with_latency():
    suite = _suite(2, 4, comm=CommParams(enabled=True, p_loss=0.25, latency=0.15))
    kin = Kinematics(2, 4, 20.0, np.random.default_rng(1))
    total = 0
    sent = {}
    ages = set()
    for k in range(1, 201):
        kin.step(0.1)
        vs = kin.rng.normal(0, 1, (2, 4, 2))
        sent[k] = vs
        f = kin.sense(suite, 0.1, v_send=vs)
        t = f["comm_t"]
        # Stamped with the payload's time, the start t_{s-1} of the period s it is sent in
        # (the estimate is that old; the send instant lies in (t_{s-1}, t_s]): with 0.15 s
        # latency it arrives in period s + 1 or s + 2, two or three periods after its stamp.
        periods = np.round(t / 0.1)
        np.testing.assert_allclose(t, 0.1 * periods, rtol=0, atol=1e-12)
        age = k - periods
        assert np.all((age == 2) | (age == 3))
        ages.update(age.tolist())
        assert np.all(f["comm_sender"] != f["comm_receiver"])
        for q in range(t.shape[0]):  # the payload is the sender's estimate at its stamp
            k_sent = int(periods[q]) + 1
            w, i = f["comm_world"][q], f["comm_sender"][q]
            np.testing.assert_array_equal(f["comm_v"][q], sent[k_sent][w, i])
        total += t.shape[0]
    assert ages == {2, 3}
    assert total == pytest.approx(2 * 4 * 3 * 200 * 0.75, rel=0.05)


def test_target_sensor_noise_and_no_target():
    n = 20000  # n worlds of one UAV, each 20 m from its target
    suite = _suite(n, 1, target=TargetSensorParams(sigma0=0.3, sigma_rel=0.02, p_miss=0.1))
    kin = Kinematics(n, 1, 100.0, np.random.default_rng(0))
    kin.step(0.1)
    tgt = kin.p[:, 0] + np.array([20.0, 0.0])
    f = kin.sense(suite, 0.1, target_p=tgt)
    seen = f["target_seen"][:, 0]
    assert abs(seen.mean() - 0.9) < 4 * math.sqrt(0.09 / n)
    e = f["target_z"][seen, 0] - np.array([20.0, 0.0])
    assert np.std(e) == pytest.approx(0.3 + 0.02 * 20.0, rel=0.03)
    assert abs(e.mean()) < 4 * 0.7 / math.sqrt(seen.sum())
    np.testing.assert_allclose(
        f["target_R"][seen, 0], np.broadcast_to(np.eye(2) * 0.49, (seen.sum(), 2, 2))
    )
    assert np.isnan(f["target_z"][~seen, 0]).all()
    f = kin.sense(suite, 0.1)  # no target
    assert not f["target_seen"].any() and np.isnan(f["target_z"]).all()
    np.testing.assert_array_equal(f["target_R"][:, 0], np.broadcast_to(np.eye(2), (n, 2, 2)))


# ----------------------------------------------------------------------------- suite
def test_same_seeds_bit_identical_different_seeds_differ():
    def run(seed):
        suite = _suite(2, 30, seed=seed, comm=CommParams(enabled=True))
        kin = Kinematics(2, 30, 60.0, np.random.default_rng(5))
        frames = []
        for _ in range(10):
            kin.step(0.1)
            frames.append(kin.sense(suite, 0.1, v_send=kin.v))
        return frames

    a, b, c = run(1), run(1), run(2)
    for fa, fb in zip(a, b):
        for k in fa:
            assert np.array_equal(fa[k], fb[k], equal_nan=True), k
    assert not all(np.array_equal(fa["obs_z"], fc["obs_z"]) for fa, fc in zip(a, c))


def test_six_thousand_uavs_in_one_world():
    N = 6000  # ~1 UAV per 20 x 20 m: a few dozen neighbours each, never N^2 pairs
    suite = _suite(1, N, seed=4, uvdar=QUIET)
    kin = Kinematics(1, N, 20.0 * math.sqrt(N), np.random.default_rng(6))
    kin.step(0.1)
    f = kin.sense(suite, 0.1)
    assert 5 * N < f["obs_world"].shape[0] < 60 * N
    # the cell list finds the pairs the reference's k-d tree finds
    ref = Uvdar(QUIET, np.random.default_rng(0))
    want = uvdar_rows(
        ref, suite.uvdar_phase, kin.p_prev, kin.p, kin.h_prev, kin.h, kin.t - 0.1, kin.t, V_MAX
    )
    np.testing.assert_array_equal(f["obs_observer"], want["obs_observer"])
    np.testing.assert_array_equal(f["obs_observed"], want["obs_observed"])
    np.testing.assert_allclose(f["obs_z"], want["obs_z"], rtol=0, atol=1e-9)


def test_bad_params_raise_naming_the_field():
    p = UvdarParams().to_core()
    p.max_range = -1.0
    with pytest.raises(ValueError, match=r"^uvdar\.max_range:"):
        p.validate()
    v = VioParams().to_core()
    v.min_features = -1
    with pytest.raises(ValueError, match=r"^vio\.min_features:"):
        v.validate()
    c = CommParams().to_core()
    c.latency = float("nan")
    sp = _core.SensorParams()
    sp.comm = c
    with pytest.raises(ValueError, match=r"^comm\.latency:"):
        _core.SensorSuite(1, 2, sp, [1, 2, 3, 4, 5, 6])
    with pytest.raises(ValueError, match=r"^seeds:"):
        _core.SensorSuite(1, 2, _core.SensorParams(), [1, 2])
    with pytest.raises(ValueError, match=r"^n_agents:"):
        _core.SensorSuite(1, 0, _core.SensorParams(), [1, 2, 3, 4, 5, 6])
    with pytest.raises(ValueError, match=r"^comm\.max_range:"):
        core = core_params(
            UvdarParams(),
            ImuParams(),
            VioParams(),
            CommParams(enabled=True),
            TargetSensorParams(),
            V_MAX,
        )
        _core.SensorSuite(1, 2000, core, [1, 2, 3, 4, 5, 6])
    suite = _suite(1, 3)
    z = np.zeros((1, 3, 2))
    with pytest.raises(ValueError, match=r"^p:"):
        suite.sense(0.0, 0.1, np.zeros((1, 2, 2)), z, z, z[..., 0], z[..., 0], z, z)
    with pytest.raises(ValueError, match=r"^t:"):
        suite.sense(0.1, 0.1, z, z, z, z[..., 0], z[..., 0], z, z)


def test_frames_kept_across_periods_stay_as_they_were():
    # The row arrays are the suite's buffers handed over (no copy) and the suite allocates
    # new ones: a frame kept while later periods are sensed must not change, and must not
    # share memory with any later frame.
    suite = _suite(2, 30, seed=4, comm=CommParams(enabled=True, max_range=60.0))
    kin = Kinematics(2, 30, 60.0, np.random.default_rng(8))
    kept, copies = [], []
    for _ in range(8):
        kin.step(0.1)
        f = kin.sense(suite, 0.1, v_send=kin.v)
        assert f["obs_world"].shape[0] > 0 and f["comm_world"].shape[0] > 0
        for earlier in kept:
            for k in ("obs_z", "obs_R", "obs_t", "obs_observer", "comm_v", "comm_sender"):
                assert not np.shares_memory(earlier[k], f[k]), k
        kept.append(f)
        copies.append({k: np.array(a, copy=True) for k, a in f.items()})
    for f, c in zip(kept, copies):
        for k in c:
            assert np.array_equal(f[k], c[k], equal_nan=True), k
            assert f[k].flags.writeable and f[k].flags.c_contiguous, k


@pytest.mark.parametrize("impl", ["cpp", "numpy"])
@pytest.mark.parametrize("three", [True, False])
def test_a_thin_sensor_claims_a_positive_definite_covariance(three, impl):
    # radial_rel = 1e-12 against a lateral sigma of ~1 m: the rotated R had rounded to an
    # indefinite matrix, which the stack refused (a valid scenario aborted in its first
    # second). The smaller variance is raised to the larger / UVDAR_CLAIM_CONDITION_MAX.
    from swarmfly._validate import det2_kept
    from swarmfly.sim.sensors import UVDAR_CLAIM_CONDITION_MAX

    n = 20000
    rng = np.random.default_rng(1)
    d = rng.uniform(0.05, 25.0, n)
    bearing = rng.uniform(-2, 2, n)
    rel = d[:, None] * np.stack([np.cos(bearing), np.sin(bearing)], axis=1)
    prm = UvdarParams(
        p_dropout=0,
        p_false=0,
        p_marker_miss=0,
        p_three_markers=float(three),
        radial_rel_3=1e-12,
        lateral_rel_3=0.05,
        radial_rel_2=1e-12,
        lateral_abs_2=1.0,
        min_range=0.01,
    )
    if impl == "cpp":
        vis, z, R = _core.uvdar_measure(prm.to_core(), 5, rel, bearing)
    else:
        vis, z, R = Uvdar(prm, np.random.default_rng(5)).measure(rel, bearing)
    assert vis.all()
    assert np.all(R[:, 0, 0] > 0) and np.all(det2_kept(R) > 0)
    eig = np.linalg.eigvalsh(R)
    # the larger variance is the model's own lateral one, the smaller its 1e-12 share
    lateral = 0.05 * np.linalg.norm(z, axis=1) if three else np.full(n, 1.0)
    np.testing.assert_allclose(eig[:, 1], lateral**2, rtol=1e-6)
    np.testing.assert_allclose(eig[:, 0] * UVDAR_CLAIM_CONDITION_MAX, lateral**2, rtol=1e-3)
