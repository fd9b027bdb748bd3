"""Tests of the batched onboard stack (swarmfly.stack): contract C3 types, validation that
names the field, determinism across thread counts, a lone agent flying to its goal at v_G,
communicated velocities reaching the tracks, and memory that grows with observations."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from swarmfly import VelocityEstimatorParams, _validate
from swarmfly.stack import OnboardStack, SensorFrame, StackOutput, StackParams

C3_FIELDS = [
    "t",
    "obs_world",
    "obs_observer",
    "obs_observed",
    "obs_t",
    "obs_z",
    "obs_R",
    "imu_acc",
    "vio_p",
    "vio_v",
    "vio_a",
    "vio_count",
    "vio_age_sum",
    "vio_ok",
    "comm_world",
    "comm_receiver",
    "comm_sender",
    "comm_t",
    "comm_v",
    "goal_L",
    "target_z",
    "target_R",
    "target_seen",
]


def line_frame(
    k: int,
    B: int,
    N: int,
    rng: np.random.Generator,
    *,
    spacing: float = 12.0,
    rng_m: float = 30.0,
    speed: float = 3.0,
    comm: bool = True,
    period: float = 0.1,
) -> SensorFrame:
    """B worlds of N agents on a line `spacing` apart moving at `speed` along x, each seeing
    the agents within `rng_m` (noisy), one velocity message per observation."""
    t = period * (k + 1)
    x = spacing * np.arange(N, dtype=float)
    rows = []
    for w in range(B):
        for i in range(N):
            lo, hi = np.searchsorted(x, [x[i] - rng_m, x[i] + rng_m])
            for j in range(lo, hi):
                if j != i:
                    rows.append((w, i, j))
    r = np.array(rows, dtype=np.int32).reshape(-1, 3)
    M = len(r)
    rel = np.stack([x[r[:, 2]] - x[r[:, 1]], np.zeros(M)], axis=1)
    sig = 0.05 * np.abs(rel[:, 0]) + 0.05
    z = rel + sig[:, None] * rng.standard_normal((M, 2))
    R = np.zeros((M, 2, 2))
    R[:, 0, 0] = R[:, 1, 1] = sig**2
    K = M if comm else 0
    ones = np.ones((B, N))
    return SensorFrame(
        t=t,
        obs_world=r[:, 0],
        obs_observer=r[:, 1],
        obs_observed=r[:, 2],
        obs_t=np.full(M, t - 0.5 * period),
        obs_z=z,
        obs_R=R,
        imu_acc=0.05 * rng.standard_normal((B, N, 2)),
        vio_p=np.stack([speed * t * ones, 0 * ones], axis=-1)
        + 0.02 * rng.standard_normal((B, N, 2)),
        vio_v=np.stack([speed * ones, 0 * ones], axis=-1) + 0.02 * rng.standard_normal((B, N, 2)),
        vio_a=0.02 * rng.standard_normal((B, N, 2)),
        vio_count=np.full((B, N), 120, dtype=np.int32),
        vio_age_sum=np.full((B, N), 180.0),
        vio_ok=np.ones((B, N), dtype=bool),
        comm_world=r[:K, 0],
        comm_receiver=r[:K, 1],
        comm_sender=r[:K, 2],
        comm_t=np.full(K, t - 0.3 * period),
        comm_v=np.stack([speed + 0.05 * rng.standard_normal(K), 0.05 * rng.standard_normal(K)], 1),
        goal_L=np.broadcast_to([500.0, 40.0], (B, N, 2)).copy(),
        target_z=np.full((B, N, 2), np.nan),
        target_R=np.broadcast_to(np.eye(2), (B, N, 2, 2)).copy(),
        target_seen=np.zeros((B, N), dtype=bool),
    )


def outputs(o: StackOutput) -> list[np.ndarray]:
    return [getattr(o, f.name) for f in dataclasses.fields(StackOutput)]


# ------------------------------------------------------------------------------ contract


def test_types_follow_c3_and_take_no_truth():
    assert [f.name for f in dataclasses.fields(SensorFrame)] == C3_FIELDS
    assert [f.name for f in dataclasses.fields(StackOutput)] == [
        "v_cmd",
        "heading_cmd",
        "p_est",
        "v_est",
        "lam",
        "n_neighbours",
    ]
    assert list(inspect.signature(OnboardStack.step).parameters) == ["self", "frame"]
    # The output is a function of the sensor rows only: two worlds given the same rows
    # (whatever truths produced them) give bit-identical outputs.
    rng = np.random.default_rng(1)
    stack = OnboardStack(2, 5, StackParams(), comm=True)
    for k in range(5):
        fk = line_frame(k, 1, 5, rng)
        dk = {n: getattr(fk, n) for n in C3_FIELDS[1:]}
        both = {
            n: np.concatenate([v, v + 1])
            if n in ("obs_world", "comm_world")
            else np.concatenate([v, v])
            for n, v in dk.items()
        }
        out = stack.step(SensorFrame(t=fk.t, **both))
        for arr in outputs(out):
            assert arr[0].tobytes() == arr[1].tobytes()


# ------------------------------------------------------------------------------ behaviour


def test_thread_count_is_bit_identical():
    B, N = 3, 9
    results = []
    for threads in (1, 2, 4):
        rng = np.random.default_rng(7)
        stack = OnboardStack(B, N, StackParams(), comm=True, threads=threads)
        assert stack.threads == threads
        run = []
        for k in range(10):
            run.extend(outputs(stack.step(line_frame(k, B, N, rng))))
        results.append(run)
    for run in results[1:]:
        for a, b in zip(results[0], run):
            assert a.dtype == b.dtype
            assert a.tobytes() == b.tobytes()


def test_lone_agent_flies_to_goal_at_group_speed():
    fp = StackParams().flocking
    stack = OnboardStack(1, 2, StackParams(), comm=False)
    # Agent 0: far goal (v_G = v_D); agent 1: goal between d_min and d_max (eq:vg ramp).
    goal = np.array([[[600.0, -800.0], [0.0, 0.5 * (fp.d_min + fp.d_max) + 10.0]]])
    for k in range(80):
        t = 0.1 * (k + 1)
        f = SensorFrame.blank(t=t, n_worlds=1, n_agents=2, goal_L=goal)
        out = stack.step(f)
        assert np.all(out.n_neighbours == 0)
    v, p = out.v_cmd[0], out.p_est[0]
    d = goal[0] - p
    assert np.linalg.norm(v[0]) == pytest.approx(fp.v_D, abs=1e-9)
    assert v[0] @ d[0] / (np.linalg.norm(v[0]) * np.linalg.norm(d[0])) == pytest.approx(
        1.0, abs=1e-9
    )
    r = np.linalg.norm(d[1])
    assert fp.d_min < r < fp.d_max  # still on the ramp
    expected = fp.v_D * (r - fp.d_min) / (fp.d_max - fp.d_min)
    # The acceleration limit lags a moving set-point by at most a_max * dt per period.
    assert np.linalg.norm(v[1]) == pytest.approx(expected, abs=fp.a_max * 0.1)
    assert v[1] @ d[1] > 0.99 * np.linalg.norm(v[1]) * r


def test_communicated_velocity_reaches_the_tracks():
    rng = np.random.default_rng(3)
    stack = OnboardStack(1, 4, StackParams(), comm=True)
    for k in range(40):
        stack.step(line_frame(k, 1, 4, rng, speed=3.0))
    ids = stack.track_ids(0, 0)
    assert ids == [1, 2]  # 12 m and 24 m away; 36 m is beyond the 30 m range
    for j in ids:
        x = stack.track_state(0, 0, j)
        assert x[2] == pytest.approx(3.0, abs=0.15)
        assert abs(x[3]) < 0.15


@pytest.mark.parametrize("latency", [0.05, 0.1, 0.15, 0.2])
def test_messages_that_arrive_after_the_period_ended_still_reach_the_tracks(latency):
    # Every track is predicted to the frame's time at the end of a period, so a message that
    # arrives in a later period is older than its track (stamped with its payload's time, the
    # start of the period it was sent in: one period late): it had been rejected as out of
    # order (most at the default 0.05 s, 50-83 % over seeds 0-3; at 0.1 s all, and the
    # flight one without communication). Now none is rejected, and at 0.1 s communication
    # changes the flight. Above 0.1 s a message is two periods late, exactly the default
    # max_velocity_lag 0.2 s (and, by the rounding of the stamps, 1 ulp over it in most
    # periods: 640 / 747 rejected at 0.15 / 0.2 s before the bound's tolerance).
    from swarmfly import sim

    over = {"duration": 6.0, "comm.enabled": True, "comm.latency": latency}
    s = sim.Simulation(sim.load_config("paper-static-goal", over), seed=0)
    log = s.run()
    stats = [s.stack.bank_stats(0, i) for i in range(s.config.n_agents)]
    assert sum(st.rejected for st in stats) == 0
    assert sum(st.late for st in stats) > 0
    no_comm = {"duration": 6.0, "stack.velocity_estimator": False}
    none = sim.Simulation(sim.load_config("paper-static-goal", no_comm), seed=0).run()
    assert not np.array_equal(log["p"], none["p"])


def test_algorithm1_estimates_reach_the_tracks_without_comm():
    # Neighbours hover (their observed relative positions do not move) while the goal lies
    # far along +x: Algorithm 1 predicts that they fly to the goal (eq:control from their
    # point of view), so its estimates pull the tracks' velocities towards +x; with the
    # estimator off the tracks only follow the positions (which move in L only as much as
    # the agent's own estimate does).
    vx = {}
    for use in (True, False):
        rng = np.random.default_rng(9)
        stack = OnboardStack(1, 3, StackParams(velocity_estimator=use), comm=False)
        for k in range(15):
            stack.step(line_frame(k, 1, 3, rng, speed=0.0, comm=False))
        vx[use] = np.array([stack.track_state(0, 1, j)[2] for j in stack.track_ids(0, 1)])
    assert np.all(vx[True] > vx[False] + 1.0)


def test_memory_grows_with_observations_not_n_squared():
    per_agent = []
    for N in (100, 1000):
        rng = np.random.default_rng(0)
        stack = OnboardStack(1, N, StackParams(), comm=True)
        for k in range(3):
            stack.step(line_frame(k, 1, N, rng, rng_m=25.0))
        assert stack.total_tracks() <= 4 * N  # 2 neighbours on each side
        per_agent.append(stack.memory_bytes() / N)
    assert per_agent[1] < 1.2 * per_agent[0]


# ------------------------------------------------------------------------------ bad input


def _fields(f: SensorFrame) -> dict:
    return {n: getattr(f, n) for n in C3_FIELDS}


def _bad(field: str, mutate, named: str | None = None):
    """A frame with `field` mutated; the error must name `named` (default: `field`)."""

    def make(f: SensorFrame) -> dict:
        d = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in _fields(f).items()}
        d[field] = mutate(d[field])
        return d

    return named or field, make


def _nan_at(a, idx):
    a = a.astype(float)
    a[idx] = np.nan
    return a


BAD = [
    _bad("obs_z", lambda a: a[:, :1]),  # wrong shape
    _bad("obs_z", lambda a: _nan_at(a, (0, 1))),  # NaN
    _bad("obs_observed", lambda a: np.where(np.arange(len(a)) == 2, 99, a)),  # out of range
    _bad("obs_world", lambda a: a - 1),  # negative index
    _bad("obs_observer", lambda a: a.astype(float) + 0.5),  # not whole numbers
    _bad("obs_R", lambda a: a * np.where(np.arange(len(a)) == 1, -1.0, 1.0)[:, None, None]),
    _bad("obs_R", lambda a: a + np.array([[0.0, 1.0], [0.0, 0.0]])),  # not symmetric
    _bad("obs_t", lambda a: a + 1.0),  # after t
    _bad("obs_t", lambda a: a - 10.0),  # before time 0
    _bad("comm_t", lambda a: a - 10.0),
    _bad("imu_acc", lambda a: _nan_at(a, (0, 1, 0))),
    _bad("imu_acc", lambda a: a.astype(str)),  # wrong dtype
    _bad("vio_p", lambda a: _nan_at(a, (0, 2, 1))),  # NaN where vio_ok
    _bad("vio_ok", lambda a: a[:, :2]),
    _bad("vio_count", lambda a: a - 500),
    _bad("vio_age_sum", lambda a: -a),
    _bad("comm_sender", lambda a: a.copy() * 0 + 7),
    _bad("comm_v", lambda a: _nan_at(a, (0, 0))),
    _bad("goal_L", lambda a: _nan_at(a, (0, 0, 0))),  # half NaN
    _bad("target_seen", lambda a: np.ones_like(a), named="target_z"),  # seen, z is NaN
    _bad("target_seen", lambda a: a.astype(float) * 0.5),  # not bool
]


@pytest.mark.parametrize(("field", "make"), BAD, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)])
def test_bad_input_raises_value_error_naming_the_field(field, make):
    rng = np.random.default_rng(5)
    good = line_frame(0, 2, 4, rng)
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        SensorFrame(**make(good))


@pytest.mark.parametrize("field", ["goal_L", "comm_v", "obs_z", "imu_acc"])
def test_step_refuses_magnitudes_a_squared_norm_cannot_carry(field):
    # Finite values beyond 1e150 pass SensorFrame's finiteness checks; the core refuses them
    # (a goal 1e300 m away used to give a zero goal term, silently).
    rng = np.random.default_rng(5)
    d = _fields(line_frame(0, 2, 4, rng))
    a = np.array(d[field], dtype=float)
    a.reshape(-1)[0] = 1e300
    d[field] = a
    stack = OnboardStack(2, 4, StackParams(), comm=True)
    with pytest.raises(ValueError, match=rf"^{field}\b.*must be finite and at most 1e150"):
        stack.step(SensorFrame(**d))


@pytest.mark.parametrize("field", ["obs_t", "comm_t"])
def test_step_refuses_a_row_stamp_before_time_zero_set_after_construction(field):
    # SensorFrame refuses it when built; the core checks the frame it is given again (a field
    # reassigned afterwards), as a NeighbourBank refuses a stamp below 0.
    rng = np.random.default_rng(5)
    frame = line_frame(0, 2, 4, rng)
    stamps = np.array(getattr(frame, field), dtype=float)
    assert stamps.size > 1
    stamps[1] = -0.01
    setattr(frame, field, stamps)
    stack = OnboardStack(2, 4, StackParams(), comm=True)
    with pytest.raises(ValueError, match=rf"^{field}\[1\]: must be finite, >= 0 and <= t"):
        stack.step(frame)
    assert stack.total_tracks() == 0


def test_bad_step_leaves_state_untouched():
    rng = np.random.default_rng(11)
    frames = [line_frame(k, 1, 4, rng) for k in range(4)]
    ref = OnboardStack(1, 4, StackParams(), comm=True)
    ref_out = [ref.step(f) for f in frames]
    stack = OnboardStack(1, 4, StackParams(), comm=True)
    stack.step(frames[0])
    stack.step(frames[1])
    with pytest.raises(ValueError, match=r"^t\b"):
        stack.step(frames[0])  # negative t step
    with pytest.raises(ValueError, match=r"^t\b"):
        stack.step(frames[1])  # zero t step
    with pytest.raises(ValueError, match=r"^imu_acc\b"):
        stack.step(line_frame(2, 2, 4, rng))  # frame for another shape
    big = _fields(frames[2])
    big["vio_count"] = np.full((1, 4), 10_000, dtype=np.int32)  # above C_f
    with pytest.raises(ValueError, match=r"^vio_count"):
        stack.step(SensorFrame(**big))
    for f, r in zip(frames[2:], ref_out[2:]):
        for a, b in zip(outputs(stack.step(f)), outputs(r)):
            assert a.tobytes() == b.tobytes()


def test_bad_construction():
    with pytest.raises(ValueError, match=r"^n_agents"):
        OnboardStack(1, 0)
    with pytest.raises(ValueError, match=r"^threads"):
        OnboardStack(1, 3, threads=0)
    with pytest.raises(ValueError, match=r"^imu_sigma"):
        StackParams(imu_sigma=-1.0)
    with pytest.raises(ValueError, match=r"^comm"):
        OnboardStack(1, 3, comm="yes")
    with pytest.raises(KeyError, match="bogus"):
        SensorFrame.blank(0.1, 1, 2, bogus=1)
    # Algorithm 1 names the focal UAV self_id inside N^i: an agent index would alias a track.
    params = StackParams(velocity=VelocityEstimatorParams(self_id=2))
    with pytest.raises(ValueError, match=r"^velocity\.self_id"):
        OnboardStack(1, 3, params, comm=False)
    OnboardStack(1, 2, params, comm=False)  # no agent 2: fine
    OnboardStack(1, 3, params, comm=True)  # no Algorithm 1 with messages: fine


def test_a_stack_without_communication_refuses_velocity_messages():
    """A frame made for a communicating stack had flown a stack built without communication
    as if it carried no messages. The refused frame changes nothing: the same stack then
    flies the same frame without its messages exactly as a fresh one does."""
    rng = np.random.default_rng(5)
    f = line_frame(0, 1, 3, rng, comm=True)
    K = len(f.comm_world)
    assert K > 0
    stack = OnboardStack(1, 3, StackParams(), comm=False)
    with pytest.raises(ValueError, match=rf"^comm_world: .*comm = false.*got {K} rows$"):
        stack.step(f)
    bare = line_frame(0, 1, 3, np.random.default_rng(5), comm=False)
    fresh = OnboardStack(1, 3, StackParams(), comm=False)
    for a, b in zip(outputs(stack.step(bare)), outputs(fresh.step(bare))):
        assert a.tobytes() == b.tobytes()


def test_the_same_velocity_message_twice_is_refused_and_changes_nothing():
    """A message repeated in one frame (receiver, sender and stamp equal) had updated the
    sender's track twice, as two independent measurements. Two messages of one sender at
    two stamps are two messages."""
    rng = np.random.default_rng(2)
    f = line_frame(0, 1, 3, rng, comm=True)
    i = 1
    names = ("comm_world", "comm_receiver", "comm_sender", "comm_t", "comm_v")
    rows = {n: np.concatenate([getattr(f, n), getattr(f, n)[i : i + 1]]) for n in names}
    dup = dataclasses.replace(f, **rows)
    K = len(f.comm_world)
    stack = OnboardStack(1, 3, StackParams(), comm=True)
    with pytest.raises(
        ValueError, match=rf"^comm_t\[{K}\]: a second message from sender .* row {i} "
    ):
        stack.step(dup)
    fresh = OnboardStack(1, 3, StackParams(), comm=True)
    for a, b in zip(outputs(stack.step(f)), outputs(fresh.step(f))):
        assert a.tobytes() == b.tobytes()  # the refused frame changed nothing
    stamps = rows["comm_t"].copy()
    stamps[-1] = f.t + 0.05  # the same sender, another stamp: two messages, both applied
    stack.step(dataclasses.replace(dup, t=f.t + 0.1, comm_t=stamps))


def test_integers_beyond_the_core_int_raise_naming_the_range(monkeypatch):
    """OnboardStack(1, 2**31), threads=10**10 and the threads setter reached pybind11 and
    raised its raw TypeError; world/agent lookups truncated floats with int()."""
    rng_ = r"must be an integer in \[1, 2147483647\]"
    with pytest.raises(ValueError, match=rf"^n_agents: {rng_}, got 2147483648"):
        OnboardStack(1, 2**31)
    with pytest.raises(ValueError, match=rf"^n_worlds: {rng_}, got 1099511627776"):
        OnboardStack(2**40, 1)
    with pytest.raises(ValueError, match=rf"^threads: {rng_}, got 10000000000"):
        OnboardStack(1, 3, threads=10**10)
    stack = OnboardStack(1, 3)
    with pytest.raises(ValueError, match=rf"^threads: {rng_}, got 10000000000"):
        stack.threads = 10**10
    with pytest.raises(ValueError, match=r"^threads: must be an integer"):
        stack.threads = True
    assert stack.threads == 1
    with pytest.raises(ValueError, match=r"^agent: must be a whole number, got 1.5"):
        stack.mrse_state(0, 1.5)
    with pytest.raises(ValueError, match=r"^world: must be an integer in \[0, 0\], got 1"):
        stack.track_ids(1, 0)
    with pytest.raises(ValueError, match=r"^uav_id: out of int64 range"):
        stack.track_state(0, 0, 2**64)
    with pytest.raises(KeyError, match=r"uav_id: no track for id 99"):
        stack.track_state(0, 0, 99)
    # A size within int but whose agents' state cannot fit in memory raises before the
    # core allocates it (the bound is the physical memory; pretend it is 1 MiB).
    monkeypatch.setattr(_validate, "_physical_memory", lambda: 2**20)
    with pytest.raises(ValueError, match=r"^n_agents: the state of 1 x 100000 agents would take"):
        OnboardStack(1, 10**5)


def test_vio_count_is_range_checked_before_the_int32_cast():
    """Where vio_ok is False any count was accepted and cast to int32: -2**32 became 0."""
    rng = np.random.default_rng(5)
    f = _fields(line_frame(0, 1, 2, rng))
    f["vio_ok"] = np.zeros((1, 2), bool)
    f["vio_count"] = np.full((1, 2), -(2**32))
    with pytest.raises(ValueError, match=r"^vio_count: must lie in \[-2147483648, 2147483647\]"):
        SensorFrame(**f)
    f["vio_count"] = np.full((1, 2), 2**31)
    with pytest.raises(ValueError, match=r"^vio_count: must lie in .*got 2147483648"):
        SensorFrame(**f)


@pytest.mark.parametrize(
    ("field", "value"),
    [("t", "0.1"), ("t", None), ("obs_z", "x"), ("vio_ok", "yes"), ("imu_acc", None)],
)
def test_a_field_reassigned_with_a_wrong_type_raises_naming_it(field, value):
    # used to be pybind11's signature dump (a TypeError) or an AttributeError
    stack = OnboardStack(1, 2)
    frame = SensorFrame.blank(0.1, 1, 2, goal_L=[50.0, 0.0])
    setattr(frame, field, value)
    with pytest.raises(ValueError, match=rf"^{field}: "):
        stack.step(frame)
    assert stack.time == 0.0  # nothing was stepped
    # a convertible value (a list, as the constructor takes) steps as the array would
    ref = OnboardStack(1, 2).step(SensorFrame.blank(0.1, 1, 2, goal_L=[50.0, 0.0]))
    frame = SensorFrame.blank(0.1, 1, 2, goal_L=[50.0, 0.0])
    frame.imu_acc = frame.imu_acc.tolist()
    assert stack.step(frame).v_cmd.tobytes() == ref.v_cmd.tobytes()


@pytest.mark.parametrize(
    ("field", "mutate", "message"),
    [
        ("vio_ok", lambda a: np.where(a, 0.5, 0.0), "must be a bool array"),
        ("vio_ok", lambda a: np.where(a, 0.5, 0.0).tolist(), "must be a bool array"),
        ("vio_count", lambda a: (a + 0.5).tolist(), "must hold whole numbers"),
        ("vio_count", lambda a: a + 0.5, "must hold whole numbers"),
        ("obs_observed", lambda a: a + 0.25, "must hold whole numbers"),
    ],
)
def test_a_field_reassigned_with_values_a_cast_would_change_raises_naming_it(
    field, mutate, message
):
    # The core took its arrays through pybind11's forcecast: 0.5 became True and 2.5 became 2,
    # and the frame was stepped on the changed values. It now takes them only as they are.
    frame = line_frame(0, 1, 3, np.random.default_rng(11))
    assert frame.vio_ok.all() and len(frame.obs_world) > 0  # the cast values would have been taken
    setattr(frame, field, mutate(getattr(frame, field)))
    stack = OnboardStack(1, 3)
    with pytest.raises(ValueError, match=rf"^{field}: {message}"):
        stack.step(frame)
    assert stack.time == 0.0  # nothing was stepped


def test_a_field_reassigned_with_the_same_values_in_another_form_steps_as_the_array():
    # Another dtype holding the same values, or a non-contiguous view: converted by the
    # frame's own checks, and the step is bit for bit that of the original frame.
    def frame() -> SensorFrame:
        return line_frame(0, 1, 3, np.random.default_rng(12))

    def strided(a: np.ndarray) -> np.ndarray:
        wide = np.zeros((*a.shape[:-1], 2 * a.shape[-1]))
        wide[..., ::2] = a
        return wide[..., ::2]

    ref = OnboardStack(1, 3).step(frame())
    for field, other in [
        ("obs_world", lambda a: a.astype(np.int64)),
        ("obs_observed", lambda a: a.astype(float)),
        ("vio_ok", lambda a: a.astype(np.int8)),
        ("imu_acc", lambda a: a.tolist()),
        ("imu_acc", strided),
        ("obs_z", strided),
    ]:
        f = frame()
        setattr(f, field, other(getattr(f, field)))
        out = OnboardStack(1, 3).step(f)
        assert out.v_cmd.tobytes() == ref.v_cmd.tobytes(), field
        assert out.p_est.tobytes() == ref.p_est.tobytes(), field


def test_a_covariance_past_the_magnitude_bound_is_refused_not_flown() -> None:
    """A UVDAR R of 1e160: its determinant overflowed to inf, which passed the
    positive-definite test, and the stack flew agent 0 to a NaN command in silence."""
    import swarmfly

    def frame(k: int, scale: float) -> SensorFrame:
        return SensorFrame.blank(
            t=0.1 * k, n_worlds=1, n_agents=2, goal_L=[[100.0, 0.0]],
            obs_world=[0], obs_observer=[0], obs_observed=[1], obs_t=[0.1 * k - 0.05],
            obs_z=[[13.0, 0.0]], obs_R=[np.eye(2) * scale],
        )  # fmt: skip

    ok = OnboardStack(1, 2)
    for k in (1, 2):
        out = ok.step(frame(k, 1e149))  # inside the bound: flown, finite
    assert np.isfinite(out.v_cmd).all()
    st = OnboardStack(1, 2)
    st.step(frame(1, 1.0))
    with pytest.raises(ValueError, match=r"^obs_R: must be finite and at most 1e150"):
        st.step(frame(2, 1e160))
    # The stack's C++ check on its own: a frame changed in place after it was built.
    f = frame(2, 1.0)
    f.obs_R[0] = np.eye(2) * 1e160
    with pytest.raises(ValueError, match=r"^obs_R\[0\]: must be at most 1e150"):
        st.step(f)
    # The core's own check, as a C++ caller reaches it.
    bank = swarmfly._core.NeighbourBank(swarmfly.NeighbourFilterParams().to_core())
    with pytest.raises(ValueError, match=r"^R: must be at most 1e150"):
        bank.update(1, 0.0, 0, np.zeros(2), np.eye(2) * 1e160)


@pytest.mark.parametrize(
    "R,ok",
    [
        ([[1.0, 1.0 - 1e-9], [1.0 - 1e-9, 1.0]], True),  # exactly symmetric, near-singular
        ([[1.0, 1.0], [1.0, 1.0]], False),  # exactly symmetric, singular
        ([[1.0, 0.5], [0.5 + 1e-12, 1.0]], True),  # symmetric within the tolerance
        # within the tolerance, det > 0, but a d - max(b^2, c^2) < 0: the kept triangle
        # of either side is indefinite
        ([[1.0, 1.0 - 5e-10], [1.0 + 4e-10, 1.0]], False),
        ([[1.0, 0.0], [1e-6, 1.0]], False),  # asymmetric beyond the tolerance
    ],
)
def test_the_stack_judges_a_covariance_row_as_the_bank_does(R, ok) -> None:
    """The frame check has a fast path for an exactly symmetric R and the full rule for the
    rest: both give the verdict of the bank's own check (and of the Python frame), with
    the same message, in the C++ check reached after the frame was built."""
    import swarmfly

    bank = swarmfly._core.NeighbourBank(swarmfly.NeighbourFilterParams().to_core())
    try:
        bank.update(1, 0.0, 0, np.zeros(2), np.array(R))
        bank_msg = None
    except ValueError as e:
        bank_msg = str(e).split(": ", 1)[1]
    assert (bank_msg is None) == ok
    f = SensorFrame.blank(
        t=0.1, n_worlds=1, n_agents=2, goal_L=[[100.0, 0.0]],
        obs_world=[0], obs_observer=[0], obs_observed=[1], obs_t=[0.05],
        obs_z=[[13.0, 0.0]], obs_R=[np.eye(2)],
    )  # fmt: skip
    kw = dict(
        t=0.1, n_worlds=1, n_agents=2, obs_world=[0], obs_observer=[0], obs_observed=[1],
        obs_t=[0.05], obs_z=[[13.0, 0.0]], obs_R=[R],
    )  # fmt: skip
    if ok:
        SensorFrame.blank(**kw)
    else:
        with pytest.raises(ValueError, match=r"^obs_R"):
            SensorFrame.blank(**kw)
    f.obs_R[0] = R  # past the Python frame's check: the C++ one judges it
    st = OnboardStack(1, 2)
    if ok:
        assert np.isfinite(st.step(f).v_cmd).all()
    else:
        with pytest.raises(ValueError) as e:
            st.step(f)
        assert str(e.value) == f"obs_R[0]: {bank_msg}"


def test_messages_of_senders_64_apart_are_two_messages_and_their_repeat_is_refused():
    """The repeat check compares pairs only when two senders share a bit (sender mod 64):
    senders 1 and 65 do, and are still two messages; 65 twice is one message twice."""

    def frame(senders: list[int]) -> SensorFrame:
        k = len(senders)
        return SensorFrame.blank(
            t=0.1, n_worlds=1, n_agents=70, comm_world=[0] * k, comm_receiver=[0] * k,
            comm_sender=senders, comm_t=[0.05] * k, comm_v=[[1.0, 0.0]] * k,
        )  # fmt: skip

    OnboardStack(1, 70, comm=True).step(frame([1, 65, 2]))
    with pytest.raises(ValueError, match=r"^comm_t\[2\]: a second message from sender 65 .*row 1 "):
        OnboardStack(1, 70, comm=True).step(frame([1, 65, 65]))


def test_a_receiver_of_many_messages_is_checked_by_sorting_and_names_the_first_repeat():
    """Beyond 64 messages two senders always share a mask bit: every pair had been compared
    (k^2 / 2, 0.19 s a step for 1000 UAVs messaging all-to-all). 400 distinct messages to one
    receiver pass; repeats are reported as the pairwise rule would: the lowest first row."""
    senders = np.repeat(np.arange(1, 201), 2)
    stamps = np.tile([0.03, 0.05], 200)

    def frame(s: np.ndarray, t: np.ndarray) -> SensorFrame:
        k = len(s)
        return SensorFrame.blank(
            t=0.1, n_worlds=1, n_agents=201, comm_world=np.zeros(k, np.int32),
            comm_receiver=np.zeros(k, np.int32), comm_sender=s, comm_t=t,
            comm_v=np.ones((k, 2)),
        )  # fmt: skip

    OnboardStack(1, 201, comm=True).step(frame(senders, stamps))
    # rows 400 and 401 repeat rows 7 and 2 (sender 4 at 0.05, sender 2 at 0.03)
    s2 = np.concatenate([senders, [4, 2]])
    t2 = np.concatenate([stamps, [0.05, 0.03]])
    with pytest.raises(ValueError, match=r"^comm_t\[401\]: .* sender 2 .*stamp of row 2 \(0\.0299"):
        OnboardStack(1, 201, comm=True).step(frame(s2, t2))
