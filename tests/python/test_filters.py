"""Neighbour filter bank (eq:model .. eq:pred): C++ against the NumPy reference,
statistical consistency, track management and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

import swarmfly
from swarmfly import MeasurementKind, NeighbourBank, NeighbourFilterParams, UpdateStatus
from swarmfly.reference.filters import A_matrix, replay_reference


def random_log(rng: np.random.Generator, n: int, n_ids: int = 3) -> dict[str, np.ndarray]:
    """An asynchronous stream: random gaps (some zero), ids, kinds and full 2x2 covariances."""
    gaps = np.where(rng.random(n) < 0.15, 0.0, rng.exponential(0.05, n))
    t = np.cumsum(gaps)
    kind = (rng.random(n) < 0.35).astype(np.int8)
    sd = rng.uniform(0.1, 2.0, (n, 2))
    rho = rng.uniform(-0.8, 0.8, n)
    R = np.empty((n, 2, 2))
    R[:, 0, 0], R[:, 1, 1] = sd[:, 0] ** 2, sd[:, 1] ** 2
    R[:, 0, 1] = R[:, 1, 0] = rho * sd[:, 0] * sd[:, 1]
    return dict(
        t=t,
        uav_id=rng.integers(0, n_ids, n),
        kind=kind,
        z=rng.normal(0, 5, (n, 2)),
        R=R,
    )


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    gate=st.sampled_from([None, 0.99, 0.9999]),
    timeout=st.sampled_from([0.2, 2.0]),
)
def test_cpp_equals_numpy_reference_on_async_streams(seed: int, gate: float | None, timeout: float):
    rng = np.random.default_rng(seed)
    params = NeighbourFilterParams(
        process_noise=rng.uniform(0.0, 3.0, 6), gate_probability=gate, timeout=timeout
    )
    log = random_log(rng, 300)
    out = swarmfly.replay(params, log)
    state, cov, nis, status = replay_reference(params, **log)
    np.testing.assert_array_equal(out.status, status)
    np.testing.assert_allclose(
        out.state, state, rtol=0, atol=1e-9 * max(1.0, np.nanmax(np.abs(state)))
    )
    np.testing.assert_allclose(out.covariance, cov, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out.nis, nis, rtol=1e-9, atol=1e-12)
    assert out.stats.updates == int(np.sum(status == UpdateStatus.APPLIED))


def test_replay_equals_step_by_step_python_api():
    rng = np.random.default_rng(7)
    log = random_log(rng, 200)
    params = NeighbourFilterParams()
    out = swarmfly.replay(params, log)
    bank = NeighbourBank(params)
    for i in range(200):
        update = bank.update_position if log["kind"][i] == 0 else bank.update_velocity
        r = update(int(log["uav_id"][i]), log["t"][i], log["z"][i], log["R"][i])
        assert r.status == out.status[i]
        if int(log["uav_id"][i]) in bank:
            np.testing.assert_array_equal(bank.state(int(log["uav_id"][i])), out.state[i])
    assert bank.stats == out.stats


def simulate_tracks(rng, q, runs, steps, dt, r_pos, r_vel, p0):
    """Truth from the filter's own model x_k = A x_{k-1} + w, w ~ N(0, diag(q) dt),
    measured alternately in position (variance r_pos) and velocity (r_vel)."""
    A = A_matrix(dt)
    x = np.zeros((runs, steps, 6))
    x0 = rng.normal(0, np.sqrt(p0), (runs, 6))
    x0[:, :2] = rng.normal(0, 20, (runs, 2))
    x[:, 0] = x0
    for k in range(1, steps):
        x[:, k] = x[:, k - 1] @ A.T + rng.normal(0, np.sqrt(q * dt), (runs, 6))
    kind = np.zeros(steps, np.int8)
    kind[1::3] = MeasurementKind.VELOCITY
    z = np.where(
        (kind == 0)[None, :, None],
        x[:, :, :2] + rng.normal(0, np.sqrt(r_pos), (runs, steps, 2)),
        x[:, :, 2:4] + rng.normal(0, np.sqrt(r_vel), (runs, steps, 2)),
    )
    R = np.where((kind == 0)[:, None, None], np.eye(2) * r_pos, np.eye(2) * r_vel)
    return x, kind, z, R


@pytest.mark.parametrize(
    "name,q",
    [
        ("constant-acceleration", np.array([1e-3, 1e-3, 1e-3, 1e-3, 1e-2, 1e-2])),
        ("manoeuvring", np.array([0.01, 0.01, 0.1, 0.1, 4.0, 4.0])),
    ],
)
def test_average_nees_inside_chi2_interval(name, q):
    rng = np.random.default_rng(2024)
    runs, steps, dt, burn_in = 60, 300, 0.1, 30
    p0 = np.array([1.0, 1.0, 4.0, 4.0, 1.0, 1.0])
    x, kind, z, R = simulate_tracks(rng, q, runs, steps, dt, r_pos=0.25, r_vel=0.04, p0=p0)
    params = NeighbourFilterParams(process_noise=q, initial_covariance=p0, gate_probability=None)
    t = np.arange(steps) * dt
    nees = np.empty((runs, steps))
    for r in range(runs):
        # a velocity row at t=0 would have no track yet; the first row is a position
        out = swarmfly.replay(
            params, dict(t=t, uav_id=np.zeros(steps, int), kind=kind, z=z[r], R=R)
        )
        err = x[r] - out.state
        nees[r] = np.einsum("ki,kij,kj->k", err, np.linalg.inv(out.covariance), err)
    avg = nees[:, burn_in:].mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], df=6 * runs) / runs
    inside = np.mean((avg >= lo) & (avg <= hi))
    print(
        f"{name}: average NEES {avg.mean():.2f} (expect 6), inside [{lo:.2f}, {hi:.2f}] at {inside:.1%}"
    )
    assert inside >= 0.90


def test_velocity_updates_keep_track_in_dropout_then_timeout_drops_it():
    bank = NeighbourBank(NeighbourFilterParams(timeout=1.0))
    bank.update_position(2, 0.0, [0.0, 0.0], np.eye(2) * 0.1)
    for k in range(1, 10):
        assert (
            bank.update_velocity(2, 0.1 * k, [5.0, 0.0], np.eye(2) * 0.01).status
            == UpdateStatus.APPLIED
        )
    bank.predict(0.95)
    assert 2 in bank
    assert bank.state(2)[0] > 1.0 and abs(bank.state(2)[2] - 5.0) < 0.2
    bank.predict(1.05)
    assert 2 not in bank
    assert bank.stats.dropped == 1
    with pytest.raises(KeyError, match="uav_id"):
        bank.state(2)


def test_ten_sigma_outlier_is_gated_and_counted():
    bank = NeighbourBank()
    for k in range(20):
        bank.update_position(3, 0.1 * k, [1.0, 1.0], np.eye(2) * 0.04)
    before = bank.state(3)
    sigma = np.sqrt(bank.covariance(3)[0, 0] + 0.04)
    r = bank.update_position(3, 2.0, [1.0 + 10 * sigma, 1.0], np.eye(2) * 0.04)
    assert r.status == UpdateStatus.GATED
    assert r.nis > chi2.ppf(0.9999, 2)
    assert bank.stats.gated == 1
    np.testing.assert_allclose(bank.state(3)[:2], before[:2], atol=1e-3)


def test_out_of_order_measurement_rejected_state_unchanged():
    bank = NeighbourBank()
    bank.update_position(5, 0.0, [0.0, 0.0], np.eye(2) * 0.1)
    bank.update_position(5, 1.0, [1.0, 0.0], np.eye(2) * 0.1)
    x, P = bank.state(5), bank.covariance(5)
    assert (
        bank.update_position(5, 0.5, [100.0, 100.0], np.eye(2) * 0.1).status
        == UpdateStatus.OUT_OF_ORDER
    )
    np.testing.assert_array_equal(bank.state(5), x)
    np.testing.assert_array_equal(bank.covariance(5), P)
    assert bank.stats.rejected == 1


def late_stream(rng, q, runs, steps, dt, lag, r_pos=0.25, r_vel=0.04, p0=None):
    """Truth from the filter's model on a grid of dt / 2; a position at every instant k dt,
    and a velocity stamped lag (a multiple of dt / 2) before it but arriving after the bank
    was predicted to it: (truth at the instants, per run a list of (kind, stamp, z, R) in
    arrival order, the instants)."""
    p0 = np.array([1.0, 1.0, 4.0, 4.0, 1.0, 1.0]) if p0 is None else p0
    h = dt / 2
    A = A_matrix(h)
    n = 2 * steps
    x = np.zeros((runs, n, 6))
    x[:, 0] = rng.normal(0, np.sqrt(p0), (runs, 6))
    for k in range(1, n):
        x[:, k] = x[:, k - 1] @ A.T + rng.normal(0, np.sqrt(q * h), (runs, 6))
    m = round(lag / h)
    assert m >= 1 and abs(lag - m * h) < 1e-12  # the velocity's stamp is a grid point
    events = []
    for r in range(runs):
        ev = []
        for k in range(steps):
            tk = 2 * k * h
            ev.append(
                (0, tk, x[r, 2 * k, :2] + rng.normal(0, np.sqrt(r_pos), 2), np.eye(2) * r_pos)
            )
            if 2 * k - m >= 0 and k > 0:
                zv = x[r, 2 * k - m, 2:4] + rng.normal(0, np.sqrt(r_vel), 2)
                ev.append((1, tk - m * h, zv, np.eye(2) * r_vel))
        events.append(ev)
    return x[:, ::2], events, 2 * h * np.arange(steps)


def run_late(params, ev, times, drop_late=False):
    """Feed one run's events: the bank predicted to each instant first, then its position,
    then the velocity stamped before it (late). Returns the states and covariances."""
    bank = NeighbourBank(params)
    states, covs = [], []
    it = iter(ev)
    pending = next(it)
    for tk in times:
        if tk > 0:
            bank.predict(tk)
        while pending is not None and (pending[1] <= tk or pending[0] == 1):
            kind, t, z, R = pending
            if not (drop_late and kind == 1):
                r = (bank.update_position if kind == 0 else bank.update_velocity)(0, t, z, R)
                assert r.status in (UpdateStatus.APPLIED, UpdateStatus.CREATED), r
            pending = next(it, None)
            if kind == 1:
                break
        states.append(bank.state(0))
        covs.append(bank.covariance(0))
    return np.array(states), np.array(covs), bank


def test_a_late_velocity_is_applied_at_its_tracks_stamp_as_the_reference_does():
    # A velocity message stamped before its track's stamp (its latency spans the bank's last
    # prediction) had been rejected as out of order: most of the default flight's messages (50-83 % over seeds 0-3).
    # It is applied through the model, v(t - lag) = v - lag a, in C++ and NumPy alike; a late
    # position, or a velocity later than max_velocity_lag, is still rejected.
    from swarmfly.reference.filters import ReferenceBank

    rng = np.random.default_rng(31)
    for _ in range(20):
        params = NeighbourFilterParams(
            process_noise=rng.uniform(0.01, 3.0, 6),
            timeout=1.0,
            max_velocity_lag=0.5,
            gate_probability=None,
        )
        bank, ref = NeighbourBank(params), ReferenceBank(params)
        t = 0.0
        for k in range(30):
            z, R = rng.normal(0, 5, 2), np.eye(2) * rng.uniform(0.01, 1.0)
            if k == 0 or rng.random() < 0.5:
                args = (0, t, z, R)
                r, (rs, rn) = bank.update_position(*args), ref.update(0, t, 0, z, R)
            else:
                lag = rng.uniform(0.0, min(0.3, t))
                r, (rs, rn) = (
                    bank.update_velocity(0, t - lag, z, R),
                    ref.update(0, t - lag, 1, z, R),
                )
                assert r.status == UpdateStatus.APPLIED or (lag == 0.0 and r.status == rs)
            assert r.status == rs
            np.testing.assert_allclose(r.nis, rn, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(bank.state(0), ref.tracks[0].x, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(bank.covariance(0), ref.tracks[0].P, rtol=1e-9, atol=1e-12)
            t += rng.uniform(0.01, 0.2)
            bank.predict(t)
            ref.predict(t)
        assert bank.stats.late > 0 and bank.stats.rejected == 0
    x, P = bank.state(0), bank.covariance(0)
    assert (
        bank.update_position(0, t - 0.05, [0.0, 0.0], np.eye(2)).status == UpdateStatus.OUT_OF_ORDER
    )
    assert (
        bank.update_velocity(0, t - 1.01, [0.0, 0.0], np.eye(2)).status == UpdateStatus.OUT_OF_ORDER
    )
    np.testing.assert_array_equal(bank.state(0), x)
    np.testing.assert_array_equal(bank.covariance(0), P)
    assert bank.stats.rejected == 2


def test_the_lag_bound_admits_the_rounding_of_stamps_built_by_adding_periods():
    # Two periods of 0.1 s after a stamp of 0.1 the track is at 0.1 + 0.1 + 0.1, and the lag
    # 0.30000000000000004 - 0.1 is one ulp over the default bound 0.2: in the stack every
    # message two periods late had been rejected that way. C++ and NumPy alike; a lag
    # clearly over the bound is still rejected.
    from swarmfly.reference.filters import ReferenceBank

    params = NeighbourFilterParams(gate_probability=None)
    t_track = 0.1 + 0.1 + 0.1
    assert t_track - 0.1 > params.max_velocity_lag
    cases = ((t_track - 0.1, UpdateStatus.APPLIED), (0.2 * (1 + 1e-6), UpdateStatus.OUT_OF_ORDER))
    for lag, want in cases:
        bank, ref = NeighbourBank(params), ReferenceBank(params)
        bank.update_position(0, t_track, [10.0, 0.0], np.eye(2))
        ref.update(0, t_track, 0, [10.0, 0.0], np.eye(2))
        r = bank.update_velocity(0, t_track - lag, [1.0, 0.0], np.eye(2))
        rs, _ = ref.update(0, t_track - lag, 1, [1.0, 0.0], np.eye(2))
        assert r.status == rs == want, lag
        np.testing.assert_allclose(bank.state(0), ref.tracks[0].x, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("lag", [0.05, 0.1])
def test_late_velocities_keep_the_filter_consistent_and_sharpen_its_velocity(lag):
    # Truth from the filter's own model; positions every 0.1 s, velocities measured lag
    # before each and delivered after the bank's prediction to it. The average NEES stays in
    # its chi-square interval, and the velocity error is smaller than with them dropped.
    # Without the acceleration's noise over the lag (q_a lag^3) the NEES grows faster with
    # the lag (docs/model/bank.md has the figures up to 0.5 s).
    rng = np.random.default_rng(2026)
    q = np.array([0.01, 0.01, 0.1, 0.1, 2.0, 2.0])
    runs, steps, dt, burn_in = 60, 150, 0.1, 20
    p0 = np.array([1.0, 1.0, 4.0, 4.0, 1.0, 1.0])
    x, events, times = late_stream(rng, q, runs, steps, dt, lag=lag, p0=p0)
    params = NeighbourFilterParams(process_noise=q, initial_covariance=p0, gate_probability=None)
    nees = np.empty((runs, steps))
    err_v = {False: [], True: []}
    for r in range(runs):
        for drop in (False, True):
            st, cov, bank = run_late(params, events[r], times, drop_late=drop)
            e = x[r] - st
            err_v[drop].append(e[burn_in:, 2:4])
            if not drop:
                assert bank.stats.late == steps - 1 and bank.stats.rejected == 0
                nees[r] = np.einsum("ki,kij,kj->k", e, np.linalg.inv(cov), e)
    avg = nees[:, burn_in:].mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], df=6 * runs) / runs
    assert np.mean((avg >= lo) & (avg <= hi)) >= 0.90, avg.mean()
    rms = {d: float(np.sqrt(np.mean(np.square(err_v[d])))) for d in err_v}
    assert rms[False] < 0.5 * rms[True], rms


def test_covariance_stays_spd_over_long_random_stream():
    rng = np.random.default_rng(4)
    log = random_log(rng, 3000, n_ids=1)
    log["R"] *= 10.0 ** rng.uniform(-6, 2, 3000)[:, None, None]
    out = swarmfly.replay(NeighbourFilterParams(gate_probability=None, timeout=1e9), log)
    P = out.covariance[np.isfinite(out.covariance[:, 0, 0])]
    np.testing.assert_allclose(P, np.swapaxes(P, 1, 2), atol=0)
    assert np.all(np.linalg.eigvalsh(P) > 0)


# ---- bad input -----------------------------------------------------------------------


@pytest.fixture
def bank():
    b = NeighbourBank()
    b.update_position(1, 0.0, [0.0, 0.0], np.eye(2))
    return b


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(z=[np.nan, 0.0]), "z"),
        (dict(z=[np.inf, 0.0]), "z"),
        (dict(z=[0.0, 0.0, 0.0]), "z"),
        (dict(z=["a", "b"]), "z"),
        (dict(z=[1 + 1j, 0]), "z"),
        (dict(t=np.nan), "t"),
        (dict(t=-1.0), "t"),
        (dict(t=np.inf), "t"),
        (dict(t="now"), "t"),
        (dict(R=[[1.0, 0.5], [0.2, 1.0]]), "R"),
        (dict(R=[[1.0, 2.0], [2.0, 1.0]]), "R"),
        (dict(R=-np.eye(2)), "R"),
        (dict(R=np.eye(3)), "R"),
        (dict(R=[[np.nan, 0], [0, 1]]), "R"),
        # beyond the core's 1e150 bound a squared norm (and R's determinant) overflows
        (dict(z=[1e200, 0.0]), "z"),
        (dict(R=np.eye(2) * 1e300), "R"),
        (dict(uav_id=1.5), "uav_id"),
        (dict(uav_id="x"), "uav_id"),
    ],
)
def test_bad_update_input_raises_naming_the_field(bank, kwargs, field):
    args = dict(uav_id=1, t=1.0, z=[0.0, 0.0], R=np.eye(2)) | kwargs
    with pytest.raises(ValueError, match=f"^{field}:"):
        bank.update_position(**args)
    with pytest.raises(ValueError, match=f"^{field}:"):
        bank.update_velocity(**args)


def test_bad_predict_and_lookup(bank):
    bank.predict(3.0)
    with pytest.raises(ValueError, match=r"^t:"):
        bank.predict(2.0)
    with pytest.raises(KeyError, match="uav_id"):
        bank.covariance(99)


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(process_noise=np.ones(5)), "process_noise"),
        (dict(process_noise=-np.ones(6)), "process_noise"),
        (dict(initial_covariance=np.zeros(6)), "initial_covariance"),
        (dict(initial_covariance=[np.nan] * 6), "initial_covariance"),
        (dict(timeout=0.0), "timeout"),
        (dict(timeout=np.nan), "timeout"),
        (dict(gate_probability=1.5), "gate_probability"),
        (dict(gate_probability=-0.1), "gate_probability"),
    ],
)
def test_bad_params_raise(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        NeighbourFilterParams(**kwargs)


@pytest.mark.parametrize(
    "change,field",
    [
        (lambda log: log.update(t=log["t"][::-1].copy()), "t"),
        (lambda log: log.update(t=log["t"][:-1]), "uav_id"),
        (lambda log: log.update(kind=np.full(len(log["t"]), 3)), "kind"),
        (lambda log: log.update(z=log["z"][:, :1]), "z"),
        (lambda log: log.__setitem__("R", np.zeros_like(log["R"])), "R"),
        (lambda log: log["z"].__setitem__((3, 0), np.nan), "z"),
        (lambda log: log["z"].__setitem__((3, 0), -1e200), "z"),
    ],
)
def test_bad_replay_log_raises(change, field):
    log = random_log(np.random.default_rng(0), 20)
    log["t"] = log["t"] + 0.01 * np.arange(20)  # strictly increasing, so reversing breaks order
    change(log)
    with pytest.raises(ValueError, match=f"^{field}:"):
        swarmfly.replay(NeighbourFilterParams(), log)


def test_replay_rejects_unknown_log_keys():
    log = random_log(np.random.default_rng(0), 5) | {"extra": 1}
    with pytest.raises(KeyError, match="extra"):
        swarmfly.replay(NeighbourFilterParams(), log)


@pytest.mark.parametrize(
    "uav_id,shown",
    [
        (1e30, r"1e\+30"),  # became -9223372036854775808, a garbage id
        (-1e19, r"-1e\+19"),
        (2.0**63, r"9\.223372036854776e\+18"),  # the first float above INT64_MAX
        (2**70, "1180591620717411303424"),  # a Python int NumPy keeps as an object
        (np.uint64(2**63), "9223372036854775808"),  # wrapped to -2**63 on the int64 cast
    ],
)
def test_uav_id_out_of_int64_range_raises_instead_of_wrapping(uav_id, shown):
    bank = NeighbourBank()
    with pytest.raises(ValueError, match=rf"^uav_id: out of int64 range, got {shown}"):
        bank.update_position(uav_id, 0.1, [1, 2], np.eye(2))
    assert bank.ids == []
    assert uav_id not in bank
    # The extremes of int64 are valid ids, as integers and as (exact) floats.
    bank.update_position(2**63 - 1, 0.1, [1, 2], np.eye(2))
    bank.update_position(-(2.0**63), 0.1, [1, 2], np.eye(2))
    assert bank.ids == [-(2**63), 2**63 - 1]


def test_replay_ids_out_of_int64_range_raise():
    log = dict(
        t=[0.0, 0.5],
        uav_id=[1e30, 1],
        kind=[0, 0],
        z=np.zeros((2, 2)),
        R=np.tile(np.eye(2), (2, 1, 1)),
    )
    with pytest.raises(ValueError, match=r"^uav_id: out of int64 range, got 1e\+30"):
        swarmfly.replay(NeighbourFilterParams(), log)
    with pytest.raises(ValueError, match=r"^store_covariance: must be a bool, got 'no'"):
        swarmfly.replay(NeighbourFilterParams(), log | dict(uav_id=[1, 1]), store_covariance="no")


def test_variances_and_stamps_are_bounded_where_the_filters_still_work() -> None:
    """Beyond 1e30 on Q / P0's diagonal (or 1e10 s of stamps) a prediction's variance
    overflowed the innovation's determinant: the update came back APPLIED with a zero gain
    (process_noise 1e160 left a track at its first position) or all NaN (t = 1e80). The
    bounds are refused naming the field; at the bounds the filters still follow the data."""
    from swarmfly._validate import TIME_MAX, VARIANCE_MAX

    big = np.full(6, VARIANCE_MAX)
    bank = NeighbourBank(NeighbourFilterParams(process_noise=big, initial_covariance=big))
    I2 = np.eye(2)
    bank.update_position(uav_id=1, t=0.0, z=[10.0, 0.0], R=I2)
    st = bank.update_position(uav_id=1, t=0.1, z=[11.0, 0.5], R=I2)
    assert st.status == UpdateStatus.APPLIED
    np.testing.assert_allclose(bank.state(1)[:2], [11.0, 0.5], atol=1e-6)  # the data wins
    assert np.isfinite(bank.covariance(1)).all()  # finite; its precision is gone (docs)
    for cls, update, rows in (
        (swarmfly.EnhancedMrse, "update_position", slice(0, 2)),
        (swarmfly.VelocityMrse, "update_velocity", slice(2, 4)),
    ):
        f = cls()
        f.predict(TIME_MAX)
        getattr(f, update)(TIME_MAX, [1.0, 0.0], I2)
        assert np.isfinite(f.state).all() and np.isfinite(f.covariance).all(), cls
        np.testing.assert_allclose(f.state[rows], [1.0, 0.0], atol=1e-3)
        with pytest.raises(ValueError, match=r"^t: must be at most 1e10 s"):
            cls().predict(1e11)
    with pytest.raises(ValueError, match=r"^process_noise: entries must be at most 1e30"):
        NeighbourFilterParams(process_noise=np.full(6, 1e31))
    with pytest.raises(ValueError, match=r"^initial_covariance: entries must be at most 1e30"):
        swarmfly.EnhancedMrseParams(initial_covariance=np.full(6, 1e31))
    with pytest.raises(ValueError, match=r"^t: must be at most 1e10 s"):
        NeighbourBank(NeighbourFilterParams()).predict(1e80)
    with pytest.raises(ValueError, match=r"^t: entries must be at most 1e10"):
        swarmfly.MeasurementLog(
            t=[0.0, 1e11], uav_id=[1, 1], kind=[0, 0], z=np.zeros((2, 2)), R=np.stack([I2] * 2)
        )
    # The core's own checks, for C++ users and core objects changed after construction.
    core = NeighbourFilterParams().to_core()
    core.process_noise = np.full(6, 1e31)
    with pytest.raises(ValueError, match=r"^process_noise: entries must be at most 1e30"):
        core.validate()
    with pytest.raises(ValueError, match=r"^t: must be finite and at most 1e10 s"):
        swarmfly._core.NeighbourBank(NeighbourFilterParams().to_core()).predict(1e80)


def test_a_small_asymmetric_covariance_is_refused_on_both_sides():
    # Symmetry is judged against the matrix's own size: with a floor at 1 this R passed,
    # its determinant positive, and the triangle the bank keeps made the track indefinite
    # (eigenvalues -3e-10 and 5e-10).
    R = np.array([[1e-10, 4e-10], [-4e-10, 1e-10]])
    with pytest.raises(ValueError, match=r"^R: must be symmetric"):
        NeighbourBank().update_position(1, 0.0, [1.0, 2.0], R)
    raw = swarmfly._core.NeighbourBank(NeighbourFilterParams().to_core())
    with pytest.raises(ValueError, match=r"R.*must be symmetric"):
        raw.update(1, 0.0, 0, [1.0, 2.0], R)
    # At unit scale, within the symmetry tolerance but with a positive full determinant
    # (+1e-10) while the triangle the bank keeps is indefinite: refused as not definite.
    near = np.array([[1.0, 1.0 - 5e-10], [1.0 + 4e-10, 1.0]])
    with pytest.raises(ValueError, match=r"^R: must be positive definite"):
        NeighbourBank().update_position(1, 0.0, [1.0, 2.0], near)
    with pytest.raises(ValueError, match=r"R.*must be positive definite"):
        raw.update(1, 0.0, 0, [1.0, 2.0], near)
    # the same matrix made symmetric, and a symmetric small one, are taken
    ok = NeighbourBank()
    ok.update_position(1, 0.0, [1.0, 2.0], np.array([[1e-10, 1e-12], [1e-12, 1e-10]]))
    assert np.all(np.linalg.eigvalsh(ok.covariance(1)[:2, :2]) > 0)
