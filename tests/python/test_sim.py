"""The simulation: world kinematics, sensor statistics, configs, runner, closed-loop presets.

The closed-loop checks of the paper's presets need the onboard stack
(:class:`swarmfly.stack.OnboardStack`); they are skipped only when that module cannot be
imported at all. The runner's own properties (determinism, scale, logs) use a small
stand-in stack defined here, so they do not depend on the stack's tuning.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import swarmfly.sim as sim
from swarmfly import _core
from swarmfly import metrics as M
from swarmfly.sim.frames import StackOutput
from swarmfly.sim.sensors import (
    Comm,
    CommParams,
    Imu,
    ImuParams,
    Uvdar,
    UvdarParams,
    Vio,
    VioParams,
)


# ----------------------------------------------------------------------------- stand-in
class StandIn:
    """Test-only stack: goal seeking plus a spring to d_des on the raw UVDAR observations."""

    def __init__(self, B: int, N: int, d_des: float = 13.0, v_d: float = 5.0) -> None:
        self.B, self.N, self.d, self.vd = B, N, d_des, v_d

    def step(self, f):
        p = f.vio_p
        static = ~np.isnan(f.goal_L[..., 0])
        g = np.where(static[..., None], f.goal_L - p, np.nan_to_num(f.target_z))
        dist = np.linalg.norm(g, axis=-1, keepdims=True)
        v = g / np.maximum(dist, 1e-9) * self.vd * np.clip((dist - 5.0) / 15.0, 0, 1)
        corr = np.zeros((self.B, self.N, 2))
        cnt = np.zeros((self.B, self.N))
        d = np.linalg.norm(f.obs_z, axis=1)
        near = d < 1.3 * self.d
        u = f.obs_z / np.maximum(d, 1e-9)[:, None]
        idx = (f.obs_world[near], f.obs_observer[near])
        np.add.at(corr, idx, (0.4 * (d[near] - self.d))[:, None] * u[near])
        np.add.at(cnt, idx, 1)
        v = v + corr / np.maximum(cnt, 1)[..., None]
        return StackOutput(
            v_cmd=v,
            heading_cmd=np.arctan2(v[..., 1], v[..., 0]),
            p_est=p.copy(),
            v_est=f.vio_v.copy(),
            lam=np.clip(f.vio_count / 200.0, 0.0, 1.0),
            n_neighbours=cnt.astype(np.int32),
        )


def _short(preset: str = "paper-static-goal", **over):
    over.setdefault("duration", 5.0)
    return sim.load_config(preset, over)


# ----------------------------------------------------------------------------- world
def test_first_order_response_and_limits():
    cfg = sim.DynamicsParams(
        tau=0.5, v_max=8.0, a_max=100.0, substeps=4, tau_spread=0.0, gust_sigma=0.0
    )
    w = sim.World(1, 2, cfg, sim.FormationParams(), sim.GoalParams(), np.random.default_rng(0))
    w.step(np.array([[[2.0, 0.0], [0.0, 1.0]]]), np.zeros((1, 2)), 0.1)
    # exact first-order response from rest: v = v_c (1 - exp(-dt / tau))
    np.testing.assert_allclose(w.v[0, 0], [2.0 * (1 - math.exp(-0.2)), 0.0], rtol=1e-12)
    np.testing.assert_allclose(w.v[0, 1], [0.0, 1.0 * (1 - math.exp(-0.2))], rtol=1e-12)
    # acceleration and speed limits
    lim = sim.DynamicsParams(
        tau=0.01, v_max=3.0, a_max=2.0, heading_rate_max=1.0, tau_spread=0.0, gust_sigma=0.0
    )
    w = sim.World(1, 1, lim, sim.FormationParams(), sim.GoalParams(), np.random.default_rng(0))
    w.step(np.array([[[50.0, 0.0]]]), np.array([[math.pi / 2]]), 0.1)
    assert np.linalg.norm(w.v[0, 0]) == pytest.approx(0.2, rel=1e-9)  # a_max dt
    assert w.heading[0, 0] == pytest.approx(0.1, abs=1e-12)  # heading_rate_max dt
    for _ in range(40):
        w.step(np.array([[[50.0, 0.0]]]), np.array([[math.pi / 2]]), 0.1)
    assert np.linalg.norm(w.v[0, 0]) == pytest.approx(3.0, rel=1e-9)
    assert w.heading[0, 0] == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize("substeps", [1, 3])
def test_dynamics_kernel_equals_numpy_reference(substeps):
    """The C++ integration kernel equals the NumPy loop it replaced, limits active and not."""
    from swarmfly.reference.world import step_dynamics

    dyn = sim.DynamicsParams(v_max=4.0, a_max=3.0, heading_rate_max=1.0, substeps=substeps)
    w = sim.World(3, 7, dyn, sim.FormationParams(), sim.GoalParams(), np.random.default_rng(2))
    rng = np.random.default_rng(5)
    ref = (w.p, w.v, w.u, w.gust, w.heading)
    for k in range(30):
        vc = rng.normal(0.0, 4.0, (3, 7, 2))  # often beyond v_max and a_max dt
        hc = rng.uniform(-4.0, 4.0, (3, 7))
        hc[0, k % 7] = np.nan  # keeps its heading
        w._rng = np.random.default_rng(k)
        noise = np.random.default_rng(k).standard_normal((substeps, 3, 7, 2))
        w.step(vc, hc, 0.1)
        out = step_dynamics(dyn, 0.1, vc, hc, w.tau_i[..., 0], noise, *ref)
        ref = out[:5]
        for got, want in zip((w.p, w.v, w.u, w.gust, w.heading, w.acc_mean), out):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.abs(w.v).max() > 1.0  # the scene moved


def test_dynamics_decay_is_the_kernels_own_and_checked():
    """The per-UAV decay the world computes once gives the kernel's results bit for bit."""
    dyn = sim.DynamicsParams(substeps=2)
    core = dyn.to_core()
    rng = np.random.default_rng(4)
    n = 9
    tau = rng.uniform(0.2, 1.0, n)
    state = [rng.normal(0, 3, (n, 2)), rng.normal(0, 3, (n, 2)), rng.normal(0, 3, (n, 2))]
    state += [rng.normal(0, 0.3, (n, 2)), rng.uniform(-3, 3, n)]
    vc, hc = rng.normal(0, 5, (n, 2)), rng.uniform(-4, 4, n)
    noise = rng.standard_normal((2, n, 2))
    decay = _core.dynamics_decay(core, 0.1, tau)
    np.testing.assert_allclose(decay, np.exp(-0.05 / tau), rtol=1e-15)  # h = dt / substeps
    plain = _core.step_dynamics(core, 0.1, vc, hc, tau, noise, *state)
    fast = _core.step_dynamics(core, 0.1, vc, hc, tau, noise, *state, decay)
    for a, b in zip(plain, fast):
        assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match=r"^decay"):
        _core.step_dynamics(core, 0.1, vc, hc, tau, noise, *state, decay[:-1])
    with pytest.raises(ValueError, match=r"^decay"):
        _core.step_dynamics(core, 0.1, vc, hc, tau, noise, *state, decay + 1.0)
    with pytest.raises(ValueError, match=r"^tau"):
        _core.dynamics_decay(core, 0.1, -tau)
    with pytest.raises(ValueError, match=r"^dt"):
        _core.dynamics_decay(core, 0.0, tau)


@pytest.mark.parametrize(
    "v_cmd, heading_cmd, dt, field",
    [
        (np.nan, 0.0, 0.1, "v_cmd"),
        (0.0, np.inf, 0.1, "heading_cmd"),
        (0.0, 0.0, -0.1, "dt"),
        (0.0, 0.0, 0.0, "dt"),
    ],
)
def test_world_step_rejects_bad_commands_unchanged(v_cmd, heading_cmd, dt, field):
    w = sim.World(
        1,
        3,
        sim.DynamicsParams(),
        sim.FormationParams(),
        sim.GoalParams(),
        np.random.default_rng(0),
    )
    p0 = w.p.copy()
    vc = np.zeros((1, 3, 2))
    vc[0, 1, 0] = v_cmd
    hc = np.zeros((1, 3))
    hc[0, 2] = heading_cmd
    with pytest.raises(ValueError, match=field):
        w.step(vc, hc, dt)
    np.testing.assert_array_equal(w.p, p0)
    assert w.t == 0.0


@pytest.mark.parametrize("traj", ["straight", "turning", "evasive"])
def test_target_trajectories(traj):
    tp = sim.TargetParams(trajectory=traj, speed=3.0, turn_rate=0.1, flee_distance=0.0)
    g = sim.GoalParams(kind="target", position=(1.0, 0.0), target=tp)
    w = sim.World(2, 3, sim.DynamicsParams(), sim.FormationParams(), g, np.random.default_rng(1))
    p0 = w.target_p.copy()
    zero = np.zeros((2, 3, 2))
    headings = []
    for _ in range(300):
        w.step(zero, np.full((2, 3), np.nan), 0.1)
        headings.append(w.target_heading.copy())
    speed = np.linalg.norm(w.target_v, axis=1)
    np.testing.assert_allclose(speed, 3.0)
    net = np.linalg.norm(w.target_p - p0, axis=1)
    if traj == "straight":
        np.testing.assert_allclose(net, 90.0, rtol=1e-9)
    elif traj == "turning":  # a circle of radius v / omega = 30 m: chord over 30 s
        np.testing.assert_allclose(net, 2 * 30.0 * abs(math.sin(0.1 * 30.0 / 2)), rtol=1e-3)
    else:
        assert np.ptp(np.unwrap(np.array(headings), axis=0), axis=0).min() > 0.4
    assert np.isnan(w.goal).all() and np.isnan(w.goal_local()).all()


def test_the_evasive_target_flees_from_where_the_swarm_is_not_where_it_will_be():
    # The target decides at the start of each substep, from the swarm's centroid there: in
    # the period in which the swarm crosses into flee_distance it still flies straight, and it
    # turns away in the next one (it had used the period's end positions, fleeing a period
    # early).
    tp = sim.TargetParams(trajectory="evasive", speed=3.0, flee_distance=20.0, evasive_period=1e9)
    g = sim.GoalParams(kind="target", position=(1.0, 0.0), target=tp)
    w = sim.World(1, 3, sim.DynamicsParams(), sim.FormationParams(), g, np.random.default_rng(4))
    keep = np.full((1, 3), np.nan)
    crossed = None
    for k in range(400):
        c_start, tgt_start, h_start = w.p.mean(axis=1), w.target_p.copy(), w.target_heading.copy()
        chase = w.target_p[:, None, :] - w.p
        v = 8.0 * chase / np.linalg.norm(chase, axis=-1, keepdims=True)
        w.step(v, keep, 0.1)
        inside_start = np.hypot(*(tgt_start - c_start)[0]) < 20.0
        inside_end = np.hypot(*(w.target_p - w.p.mean(axis=1))[0]) < 20.0
        if crossed is None and not inside_start and inside_end:
            crossed = k
            np.testing.assert_array_equal(w.target_heading, h_start)  # not yet
        elif crossed is not None:
            assert not np.array_equal(w.target_heading, h_start)  # fleeing now
            break
    assert crossed is not None


# ----------------------------------------------------------------------------- UVDAR
def _uvdar(**kw):
    base = {"p_dropout": 0.0, "p_false": 0.0, "p_marker_miss": 0.0}
    base.update(kw)
    return Uvdar(UvdarParams(**base), np.random.default_rng(42))


def test_uvdar_field_of_view_range_and_blind_spot():
    u = _uvdar()
    ang = np.radians([0.0, 150.0, 159.0, 161.0, 180.0, -159.0, -161.0])
    rel = 10.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    vis, z, R = u.measure(rel, np.zeros(len(ang)))
    assert vis.tolist() == [True, True, True, False, False, True, False]
    assert np.isnan(z[~vis]).all() and np.isnan(R[~vis]).all()
    # the blind spot turns with the heading
    vis, _, _ = u.measure(rel, np.full(len(ang), math.pi))
    assert vis[4] and not vis[0]
    vis, _, _ = u.measure(np.array([[29.0, 0.0], [31.0, 0.0]]), np.zeros(2))
    assert vis.tolist() == [True, False]


def test_uvdar_single_marker_uses_distance_guess_and_misses():
    u = _uvdar(p_three_markers=0.0, p_marker_miss=0.5)
    rel = np.tile([[20.0, 0.0]], (20000, 1))
    vis, z, R = u.measure(rel, np.zeros(20000))
    # 2 markers, each missed with 0.5: P(none) = 0.25, P(one) = 0.5
    assert vis.mean() == pytest.approx(0.75, abs=0.015)
    d = np.linalg.norm(z[vis], axis=1)
    single = np.isclose(d, 13.0)
    assert single.mean() == pytest.approx(2 / 3, abs=0.02)
    # single-marker rows claim the large radial sigma (10 m) along the bearing
    zs, Rs = z[vis][single], R[vis][single]
    um = zs / np.linalg.norm(zs, axis=1)[:, None]
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", um, Rs, um), 100.0, rtol=1e-9)


def test_uvdar_dropouts_false_detections_and_heavy_tails():
    u = _uvdar(p_dropout=0.2)
    rel = np.tile([[10.0, 0.0]], (20000, 1))
    vis, _, _ = u.measure(rel, np.zeros(20000))
    assert vis.mean() == pytest.approx(0.8, abs=0.015)
    u = _uvdar(p_false=0.1, p_three_markers=1.0)
    vis, z, _ = u.measure(rel, np.zeros(20000))
    far = np.linalg.norm(z - rel, axis=1) > 6.0  # > 6 sigma of a true detection
    assert far.mean() == pytest.approx(0.1 * 0.8, abs=0.02)  # outliers land anywhere in range
    g = _uvdar(p_three_markers=1.0).measure(rel, np.zeros(20000))[1][:, 0] - 10.0
    t = _uvdar(p_three_markers=1.0, non_gaussian=True).measure(rel, np.zeros(20000))[1][:, 0] - 10.0
    assert np.std(t) == pytest.approx(np.std(g), rel=0.15)

    def kurt(x):
        return np.mean((x - x.mean()) ** 4) / np.var(x) ** 2

    assert kurt(t) > kurt(g) + 2.0


# ----------------------------------------------------------------------------- IMU / VIO / comm
def test_imu_noise_density_and_bias_walk():
    p = ImuParams(bias_initial_sigma=0.0, bias_random_walk=0.01)
    imu = Imu(p, 1, 2000, np.random.default_rng(0))
    out = [imu.measure(np.zeros((1, 2000, 2)), 0.1) for _ in range(100)]
    first = out[0]
    # one sample of the period mean: sigma = density / sqrt(dt)
    assert np.std(first) == pytest.approx(0.08 / math.sqrt(0.1), rel=0.03)
    # bias after 10 s: random walk sigma = rw sqrt(t)
    assert np.std(imu.bias) == pytest.approx(0.01 * math.sqrt(10.0), rel=0.05)


def _fly_vio(ground, speed=5.0, steps=600, n=200):
    vio = Vio(VioParams(ground=ground), 1, n, np.random.default_rng(7))
    v = np.zeros((1, n, 2))
    v[..., 0] = speed
    outs = [vio.step(v * 0.1, v, np.zeros_like(v), 0.1) for _ in range(steps)]
    return outs


def test_vio_feature_tracks_by_ground_texture():
    res = {g: _fly_vio(g) for g in ("textured", "grass", "featureless")}
    mean_count = {g: np.mean([o.count for o in outs[100:]]) for g, outs in res.items()}
    assert mean_count["textured"] == pytest.approx(200, abs=2)
    assert 120 < mean_count["grass"] < 195
    assert mean_count["featureless"] < 20
    for outs in res.values():
        assert max(o.count.max() for o in outs) <= 200
    # mean track age ~ 1 / hazard = 1 / (v / footprint + texture loss) over grass
    ages = np.mean([o.age_sum.sum() / o.count.sum() for o in res["grass"][100:]])
    assert ages == pytest.approx(1.0 / (5.0 / 8.0 + 0.2), rel=0.15)
    # featureless ground fails (below 5 tracks) at speed, the others practically never
    fail = {g: 1.0 - np.mean([o.ok.mean() for o in outs]) for g, outs in res.items()}
    assert fail["featureless"] > 0.05 and fail["textured"] == 0.0 and fail["grass"] < 0.01
    # slower flight over grass keeps more features than fast flight
    assert np.mean([o.count for o in _fly_vio("grass", 1.0)[100:]]) > mean_count["grass"]
    # drift grows as tracking quality falls: final position error per ground
    err = {
        g: np.linalg.norm(outs[-1].p - 5.0 * 60.0 * np.array([1.0, 0.0]), axis=-1)
        for g, outs in res.items()
    }
    assert np.median(err["textured"]) < np.median(err["grass"]) < np.median(err["featureless"])


def test_comm_rate_loss_latency():
    c = Comm(CommParams(enabled=True, p_loss=0.25, latency=0.15), 1, 4, np.random.default_rng(0))
    p = np.zeros((1, 4, 2))
    got = []
    for k in range(1, 201):
        m = c.step((k - 1) * 0.1, k * 0.1, p, np.full((1, 4, 2), float(k)))
        # stamped t_{s-1}, the time of the payload sent in period s (here s itself), and
        # arriving 0.15 s after a send instant in (t_{s-1}, t_s]: in period s + 1 or s + 2
        np.testing.assert_array_equal(m.t, (m.v[:, 0] - 1.0) * 0.1)
        assert np.all(np.isin(k - m.v[:, 0], (1.0, 2.0)))
        assert np.all(m.sender != m.receiver)
        got.append(len(m.t))
    # 4 senders x 3 receivers x 10 Hz x 20 s, a quarter lost
    assert sum(got) == pytest.approx(4 * 3 * 200 * 0.75, rel=0.05)
    off = Comm(CommParams(enabled=False), 1, 4, np.random.default_rng(0))
    assert len(off.step(0.0, 0.1, p, p).t) == 0


# ----------------------------------------------------------------------------- configs
def test_presets_load_and_round_trip_through_toml(tmp_path):
    names = sim.list_presets()
    assert {"paper-static-goal", "paper-interception"} <= set(names)
    for name in names:
        cfg = sim.load_config(name)
        again = sim.SimConfig.from_dict(tomllib.loads(cfg.to_toml()))
        assert again == cfg
    cfg = sim.load_config("paper-static-goal")
    assert (cfg.n_agents, cfg.goal.position, cfg.vio.ground) == (6, (200.0, 0.0), "grass")
    assert sim.load_config("paper-interception").goal.kind == "target"
    f = tmp_path / "mine.toml"
    f.write_text("n_agents = 9\n[comm]\nenabled = true\n[uvdar]\nmax_range = 25.0\n")
    mine = sim.load_config(f)
    assert (mine.n_agents, mine.comm.enabled, mine.uvdar.max_range) == (9, True, 25.0)


@pytest.mark.parametrize(
    ("over", "exc", "match"),
    [
        ({"uvdar.rate_hz": -10.0}, ValueError, "uvdar.rate_hz"),
        ({"comm.rate_hz": 0.0}, ValueError, "comm.rate_hz"),
        ({"imu.noise_density": -1.0}, ValueError, "imu.noise_density"),
        ({"n_agents": 0}, ValueError, "n_agents"),
        ({"n_worlds": 0}, ValueError, "n_worlds"),
        ({"n_agents": 2.5}, ValueError, "n_agents"),
        ({"uvdar.colour": "uv"}, KeyError, "uvdar.colour"),
        ({"bogus": 1}, KeyError, "bogus"),
        ({"goal.target.sped": 1.0}, KeyError, "goal.target.sped"),
        ({"dt": "fast"}, ValueError, "dt"),
        ({"comm.enabled": 1}, ValueError, "comm.enabled"),
        ({"vio.ground": "sand"}, ValueError, "vio.ground"),
        ({"uvdar.p_marker_miss": 1.5}, ValueError, "uvdar.p_marker_miss"),
        ({"goal.position": [1.0]}, ValueError, "goal.position"),
        ({"uvdar": 3}, ValueError, "uvdar"),
    ],
)
def test_bad_configs_raise_naming_the_key(over, exc, match):
    with pytest.raises(exc, match=match.replace(".", r"\.")):
        sim.load_config("paper-static-goal", over)


def test_cli_presets_show_and_bad_input(tmp_path):
    from swarmfly import cli

    assert cli.parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    with pytest.raises(ValueError, match="--seeds"):
        cli.parse_seeds("4-1")
    r = subprocess.run(
        [sys.executable, "-m", "swarmfly.cli", "show", "paper-interception", "--set", "n_agents=7"],
        capture_output=True,
        text=True,
        check=True,
    )
    shown = sim.SimConfig.from_dict(tomllib.loads(r.stdout))
    assert shown.n_agents == 7 and shown.goal.target.trajectory == "evasive"
    assert cli.main(["show", "paper-static-goal", "--set", "uvdar.nope=1"]) == 2
    assert cli.main(["presets"]) == 0


# ----------------------------------------------------------------------------- runner
def _run(cfg, seed, stack=None):
    stack = stack or StandIn(cfg.n_worlds, cfg.n_agents)
    return sim.Simulation(cfg, seed=seed, stack=stack).run()


def test_same_seed_bit_identical_different_seeds_differ(tmp_path):
    cfg = _short(n_worlds=2, **{"comm.enabled": True})
    a, b, c = _run(cfg, 3), _run(cfg, 3), _run(cfg, 4)
    assert a.arrays.keys() == b.arrays.keys()
    for k in a.arrays:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert not np.array_equal(a["p"], c["p"])
    assert not np.array_equal(a["vio_count"], c["vio_count"])
    # the two worlds of one run are independent draws
    assert not np.array_equal(a["p"][0], a["p"][1])
    paths = a.save(tmp_path)
    back = sim.SimLog.load(paths[0])
    assert back.config == dataclasses.replace(cfg, seed=3) and back.seed == 3
    for k in a.arrays:
        assert np.array_equal(a[k], back[k], equal_nan=True), k


@pytest.mark.parametrize(
    ("preset", "over"),
    [
        ("paper-static-goal", {"formation.layout": "random"}),  # tau spread, random discs
        # the evasive target: heading, and the flee bearing (the swarm starts within 60 m)
        ("paper-interception", {"goal.target.flee_distance": 60.0}),
    ],
)
def test_a_flight_does_not_depend_on_numpys_transcendental_kernels(monkeypatch, preset, over):
    # On a CPU with AVX-512, NumPy's exp, sin, cos and arctan2 run vector kernels whose last
    # bits differ from the C library's (numpy/numpy#23523): a seed flew differently, bit for
    # bit, on another kind of CPU. Here NumPy's results are moved by 4 ulp (the largest error
    # of those kernels, numpy/numpy#19478), as such a CPU would move some of them; the flight
    # must not change. (By 1 ulp a heading's change can vanish in wrap_angle's + pi.)
    cfg = _short(preset, n_worlds=2, duration=20.0, **over)
    ref = sim.Simulation(cfg, seed=5).run()

    def moved_by_4_ulp(f):
        def g(*a, **k):
            r = f(*a, **k)
            for _ in range(4):
                r = np.nextafter(r, np.inf)
            return r

        return g

    for name in ("exp", "sin", "cos", "arctan2"):
        monkeypatch.setattr(np, name, moved_by_4_ulp(getattr(np, name)))
    assert np.exp(0.0) != 1.0  # the patch is in force
    moved = sim.Simulation(cfg, seed=5).run()
    for k in ref.arrays:
        assert np.array_equal(ref[k], moved[k], equal_nan=True), k


def test_frames_hold_sensor_data_not_truth():
    cfg = _short(duration=1.0)
    s = sim.Simulation(cfg, seed=0, stack=StandIn(1, 6))
    for _ in range(5):
        frame, _ = s.step()
    t = s.world.t  # the frame ends the period the world has just flown
    assert frame.t == pytest.approx(t) and t == pytest.approx(5 * cfg.dt)
    assert np.all(frame.obs_t <= t + 1e-12) and np.all(frame.obs_t > t - cfg.dt)
    assert np.all(frame.obs_observer != frame.obs_observed)
    key = frame.obs_world.astype(np.int64) * 1000 + frame.obs_observer
    assert np.all(np.diff(key) >= 0)  # grouped by world, then observer
    assert frame.obs_R.shape == (frame.obs_z.shape[0], 2, 2)
    np.testing.assert_allclose(frame.goal_L, s.world.goal[:, None] - s.world.start)
    assert frame.vio_count.dtype == np.int32 and frame.vio_ok.dtype == bool


def test_two_hundred_uav_world_runs_100_periods():
    # With communication: without it the stack's Algorithm 1 costs ~7 ms per UAV-period at
    # this density (measured), which would make this test take minutes.
    cfg = _short(n_agents=200, duration=10.0, **{"log.every": 10, "comm.enabled": True})
    stack = sim.make_stack(cfg)
    log = sim.Simulation(cfg, seed=0, stack=stack).run()
    assert log.n_steps == 100
    assert log["p"].shape == (1, 11, 200, 2)  # periods 1, 11, ..., 91 and the last, 100
    assert np.isfinite(log["p"]).all() and np.isfinite(log["v_cmd"]).all()
    assert log["n_obs"].min() > 200  # everyone sees several neighbours


# ----------------------------------------------------------------------------- presets, closed loop
FLAGSHIP_SEEDS = (0, 1)


@pytest.fixture(scope="module")
def flagship_logs():
    out = {}
    for comm in (True, False):
        cfg = sim.load_config(
            "paper-static-goal", {"comm.enabled": comm, "n_worlds": len(FLAGSHIP_SEEDS)}
        )
        out[comm] = sim.Simulation(cfg, seed=FLAGSHIP_SEEDS[0]).run()
    return out


@pytest.mark.parametrize("comm", [True, False])
def test_flagship_no_collisions_cvr_and_spacing(flagship_logs, comm):
    m = flagship_logs[comm].metrics()
    assert (m["collisions"] == 0).all(), m["min_distance"]
    assert (m["lost"] == 0).all()
    assert (m["cvr_mean"] >= 0.85).all(), m["cvr_mean"]
    assert ((m["d_n"] >= 11.0) & (m["d_n"] <= 18.0)).all(), m["d_n"]
    assert (m["goal_distance_final"] < 25.0).all()


def test_flagship_sigma_d_larger_without_comm(flagship_logs):
    with_comm = flagship_logs[True].metrics()["sigma_d"].mean()
    without = flagship_logs[False].metrics()["sigma_d"].mean()
    assert without > with_comm


def _flagship_mean(metric: str, comm: bool, over: dict) -> float:
    """``metric`` averaged over two worlds of the full flagship flight with ``over`` set."""
    cfg = sim.load_config("paper-static-goal", {"comm.enabled": comm, "n_worlds": 2, **over})
    return float(np.mean(sim.Simulation(cfg, seed=0).run().metrics()[metric]))


@pytest.mark.parametrize("comm", [True, False])
def test_velocity_disturbance_makes_the_swarm_less_regular(comm):
    # The claim experiments/table2_sensitivity.py and docs/model/sim.md rest on: the gusts
    # (velocity-tracking error) are what spreads the neighbour distances, and more so
    # without communication, where no UAV can know its neighbours' disturbance (32 runs:
    # sigma_d 1.12 -> 2.45 m with comm, 1.19 -> 3.39 m without, from gust 0 to 1 m/s).
    calm = _flagship_mean("sigma_d", comm, {"dynamics.gust_sigma": 0.0})
    gusty = _flagship_mean("sigma_d", comm, {"dynamics.gust_sigma": 1.0})
    assert gusty > calm + (0.6 if comm else 1.2), (calm, gusty)


@pytest.mark.parametrize("comm", [True, False])
def test_a_uvdar_range_under_estimate_widens_the_swarm(comm):
    # The paper blames UVDAR ranging for d_n > d_des: a UAV that measures its neighbours
    # 10 % nearer than they are holds them about 10 % (1.3 m at 13 m) further away
    # (32 runs: d_n 12.44 -> 13.51 m with comm, 12.32 -> 13.17 m without); a sign error
    # in the bias would narrow it.
    unbiased = _flagship_mean("d_n", comm, {"uvdar.radial_bias_rel": 0.0})
    short = _flagship_mean("d_n", comm, {"uvdar.radial_bias_rel": -0.1})
    assert short > unbiased + 0.5, (unbiased, short)


def test_table2_sensitivity_quick_mode_writes_every_point(tmp_path):
    import csv
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "experiments" / "table2_sensitivity.py"
    args = ["--quick", "--backend", "serial", "--no-progress", "--out", str(tmp_path)]
    r = subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,  # a hang fails this test, not the whole run
    )
    assert "paper Table II" in r.stdout and "combinations" in r.stdout
    assert (tmp_path / "table2_sensitivity.png").stat().st_size > 10_000
    with open(tmp_path / "table2_sensitivity.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # every knob value and every combination, each with comm on and off (2 worlds each)
    spec = importlib.util.spec_from_file_location("table2", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    # the five effects docs/model/sim.md ("Toward Table II") reports, none dropped
    studied = ["dynamics.gust_sigma", "uvdar.radial_bias_rel", "uvdar.radial_rel_3"]
    studied += ["dynamics.tau_spread", "stack.velocity.q1"]
    assert [k for k, _, _ in mod.KNOBS] == studied
    assert {x["study"] for x in rows} == {*studied, "combination"}
    for key, _, values in mod.KNOBS:
        got = {(float(x[key]), x["comm.enabled"]) for x in rows if x["study"] == key}
        assert got == {(float(v), c) for v in values for c in ("True", "False")}, key
    combos = [x for x in rows if x["study"] == "combination"]
    assert len(combos) == 2 * 2 * len(mod.COMBOS)
    assert all(math.isfinite(float(x["sigma_d"])) for x in rows)


def test_interception_follows_target_without_collision_or_loss():
    cfg = sim.load_config("paper-interception", {"n_worlds": 2})
    log = sim.Simulation(cfg, seed=0).run()
    m = log.metrics()
    assert (m["collisions"] == 0).all()
    assert (m["lost"] == 0).all()
    # the target flies ~270 m; the swarm stays with it
    assert (m["target_distance_mean"] < 30.0).all(), m["target_distance_mean"]
    assert (m["target_distance_final"] < 35.0).all()
    path = np.linalg.norm(np.diff(log["target_p"], axis=1), axis=-1).sum(axis=1)
    assert (path > 200.0).all()


# ----------------------------------------------------------------------------- perfect sensing
@pytest.mark.parametrize("controller", ["flocking", "vasarhelyi"])
def test_perfect_sensing_controllers_fly_to_the_goal(controller):
    cfg = _short(duration=20.0, mode="perfect", controller=controller, n_worlds=2)
    log = sim.Simulation(cfg, seed=0).run()
    m = log.metrics()
    assert (m["collisions"] == 0).all() and (m["lost"] == 0).all()
    # 20 s toward a goal 200 m away: well under way at about v_D
    progress = log["p"][:, -1].mean(axis=1)[:, 0] - log["p"][:, 0].mean(axis=1)[:, 0]
    assert (progress > 60.0).all(), progress
    assert (m["v_error"] == 0).all() and (m["lambda_min"] == 1).all()
    assert log["n_obs"].sum() == 0  # no sensor simulation in perfect mode


def test_a_truth_reading_stack_must_read_this_simulations_world():
    # PerfectSensing built on another Simulation's world would fly on that world's frozen
    # truth; mode = "perfect" builds it on the right one, and that one is accepted as stack=.
    from swarmfly.sim.perfect import PerfectSensing

    cfg = _short(duration=2.0, mode="perfect")
    other = sim.Simulation(cfg, seed=0)
    with pytest.raises(ValueError, match=r"^stack: reads the truth of a world"):
        sim.Simulation(cfg, seed=0, stack=PerfectSensing(other.world, cfg))
    s = sim.Simulation(cfg, seed=0)
    assert isinstance(s.stack, PerfectSensing) and s.stack.world is s.world


def test_perfect_sensing_rejects_unknown_control_key():
    # checked when the configuration is built, before any Simulation
    with pytest.raises(KeyError, match=r"control\.kp_typo"):
        _short(mode="perfect", control={"kp_typo": 1.0})


def test_cli_run_writes_logs(tmp_path, capsys):
    from swarmfly import cli

    rc = cli.main(
        [
            "run",
            "paper-static-goal",
            "--seeds",
            "0-1",
            "--out",
            str(tmp_path),
            "--quiet",
            "--set",
            "mode='perfect'",
            "--set",
            "duration=3.0",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "seed 0:" in out and "seed 1:" in out
    files = sorted(p.name for p in tmp_path.iterdir())
    assert "paper-static-goal-seed1.npz" in files and "paper-static-goal-seed1.toml" in files
    again = sim.load_config(tmp_path / "paper-static-goal-seed1.toml")
    assert again.seed == 1 and again.mode == "perfect" and again.duration == 3.0
    # the saved configuration reruns the same flight (its own seed, bit for bit)
    rerun = tmp_path / "rerun"
    assert (
        cli.main(
            ["run", str(tmp_path / "paper-static-goal-seed1.toml"), "--out", str(rerun), "--quiet"]
        )
        == 0
    )
    with (
        np.load(tmp_path / "paper-static-goal-seed1.npz") as a,
        np.load(rerun / "paper-static-goal-seed1.npz") as b,
    ):
        assert a.files == b.files
        for k in a.files:
            assert np.array_equal(a[k], b[k], equal_nan=True), k


class TrackingStandIn(StandIn):
    """StandIn that also exposes neighbour tracks: truth plus noise of a known covariance."""

    sigma = 0.5

    def __init__(self, B, N, world):
        super().__init__(B, N)
        self.world = world
        self.rng = np.random.default_rng(5)

    def step(self, f):
        out = super().step(f)
        self.p_est = out.p_est
        return out

    def track_ids(self, b, i):
        return [j for j in range(self.N) if j != i] + [10_000]  # plus a foreign id (ignored)

    def track_state(self, b, i, j):
        w = self.world
        x = np.zeros(6)
        x[:2] = self.p_est[b, i] + (w.p[b, j] - w.p[b, i]) + self.rng.normal(0, self.sigma, 2)
        return x

    def track_covariance(self, b, i, j):
        return np.eye(6) * self.sigma**2


def test_neighbour_track_logging_and_nees():
    cfg = _short(duration=3.0, n_worlds=2, **{"log.tracks": True, "log.tracks_every": 5})
    s = sim.Simulation(cfg, seed=0, stack=StandIn(2, 6))
    s.stack = TrackingStandIn(2, 6, s.world)
    log = s.run()
    assert log["trk_x"].shape[0] == 2 * 6 * 5 * 6  # worlds x agents x neighbours x records
    assert set(np.unique(log["trk_id"])) <= set(range(6))
    nees = log.metrics()["neighbour_nees"]
    assert nees.shape == (2,)
    assert np.all((nees > 1.6) & (nees < 2.4)), nees  # chi2(2) mean over 180 rows per world


def _track_errors(over: dict) -> tuple[float, float, float]:
    """Mean neighbour NEES, RMS radial error and RMS claimed radial sigma of the packaged
    stack's tracks over two worlds of the flagship flight, past take-off (t > 5 s)."""
    cfg = sim.load_config(
        "paper-static-goal", {"n_worlds": 2, "log.tracks": True, "log.tracks_every": 5, **over}
    )
    log = sim.Simulation(cfg, seed=0).run()
    te = log.track_errors()
    late = te["t"] > 5.0
    e = te["p_error"][late]
    P = log["trk_P"][late][:, :2, :2]
    u = log["trk_true_rel"][late][:, :2]
    u /= np.linalg.norm(u, axis=1)[:, None]
    radial = np.sqrt(np.mean(np.einsum("ki,ki->k", e, u) ** 2))
    claimed = np.sqrt(np.mean(np.einsum("ki,kij,kj->k", u, P, u)))
    return float(np.mean(te["p_nees"][late])), float(radial), float(claimed)


def test_algorithm_1_starts_from_rest_without_running_ahead_of_the_uavs():
    # Every estimate restarts at take-off from the bank's velocity. Its first estimated
    # command had not been acceleration-limited while every UAV limits its own: over the
    # first 2 s the tracks' velocities were 0.99 m/s RMS per axis off (3.6x the steady
    # flight's) with a velocity NEES of 12.3 over (1, 2] s (seed 0, 2 worlds;
    # experiments/track_errors.py has the table). Now 0.42 m/s (1.5x) and 0.97. This guards
    # the limit; that a restarted estimate is not fused again (which leaves these figures
    # alone) is the C++ tests' Stack.ARestartedVelocityEstimateIsNotFusedIntoTheBank and
    # StackByHand.
    cfg = sim.load_config(
        "paper-static-goal",
        {"comm.enabled": False, "n_worlds": 2, "log.tracks": True, "log.tracks_every": 1},
    )
    te = sim.Simulation(cfg, seed=0).run().track_errors()
    t, e, n = te["t"], te["v_error"], te["v_nees"]

    def rms(m):
        return float(np.sqrt(np.mean(e[m] ** 2)))

    start, steady = rms(t <= 2.0), rms(t > 5.0)
    assert start < 2.0 * steady, (start, steady)
    settling = float(np.mean(n[(t > 1.0) & (t <= 2.0)]))
    assert settling < 4.0, settling


def test_the_packaged_stack_logs_the_covariance_of_each_track_it_logs():
    # The stack's own covariances, not a stand-in's: Algorithm 1's velocity estimates enter
    # the bank as independent measurements of a claimed sigma (model_sigma) while their
    # errors persist, so the tracks claim too small a position covariance without
    # communication (these 2 worlds: NEES 11.8 at model_sigma 0.3, radial error 0.94 m
    # against a claimed 0.34 m; 3.3 and 0.57 m at 1.5; with communication NEES 8.4). A
    # larger model_sigma must raise the claim and lower the NEES while the error itself
    # stays: were track_covariance another track's, a stale or a constant matrix, NEES and
    # claim would not follow model_sigma.
    nees_03, err_03, claim_03 = _track_errors({"comm.enabled": False})
    nees_15, err_15, claim_15 = _track_errors(
        {"comm.enabled": False, "stack.velocity.model_sigma": 1.5}
    )
    # With communication every message now enters the bank (late ones retrodicted): its
    # tracks are as accurate as Algorithm 1's and over-confident alike (NEES 8.4 at the
    # default comm_velocity_sigma 0.3, 4.1 at 1.0), the claim following the message's sigma.
    nees_comm, err_comm, claim_comm = _track_errors({"comm.enabled": True})
    nees_c10, _, claim_c10 = _track_errors({"comm.enabled": True, "stack.comm_velocity_sigma": 1.0})
    # the bank alone (no Algorithm 1, velocities from the UVDAR positions only) is nearly
    # consistent and less accurate: NEES 2.7, radial error 1.42 m against a claimed 1.12 m
    nees_none, err_none, _ = _track_errors(
        {"comm.enabled": False, "stack.velocity_estimator": False}
    )
    assert nees_none < 4.0 and err_none > 1.2 * err_03, (nees_none, err_none, err_03)
    assert claim_15 > 1.4 * claim_03, (claim_03, claim_15)
    assert nees_15 < 0.5 * nees_03, (nees_03, nees_15)
    assert abs(err_15 - err_03) < 0.2 * err_03, (err_03, err_15)
    assert err_comm < 0.8 * err_none, (err_comm, err_none)
    assert claim_c10 > 1.3 * claim_comm and nees_c10 < 0.6 * nees_comm, (nees_comm, nees_c10)
    assert err_03 > 1.5 * claim_03  # the over-confidence docs/model/sim.md reports


def test_perfect_sensing_limits_acceleration_and_claims_exact_positions():
    # Perfect mode had returned the law's command without its acceleration limit (2.8 m/s^2
    # under control.a_max = 0.5), and claimed a 0.01 m position sigma, so that
    # control.max_position_sigma = 0.0099 dropped every neighbour.
    over = {"mode": "perfect", "stack": {}, "duration": 3.0}
    for a_max in (0.5, 3.0):
        log = sim.Simulation(
            sim.load_config("paper-static-goal", {**over, "control.a_max": a_max}), seed=0
        ).run()
        acc = np.linalg.norm(np.diff(log["v_cmd"], axis=1), axis=-1) / 0.1
        assert acc.max() <= a_max * (1 + 1e-9), (a_max, acc.max())
    log = sim.Simulation(
        sim.load_config("paper-static-goal", {**over, "control.max_position_sigma": 0.0099}), seed=0
    ).run()
    assert log["n_neighbours"][:, 5:].mean() > 2.0


def test_the_first_command_is_limited_over_the_scenarios_own_period():
    # The stack assumed a first period of stack.nominal_period = 0.1 s whatever dt was: at
    # dt = 0.01 the first command after the hover jumped 0.36 m/s (35.9 m/s^2 under a_max 3).
    # Unless set, it follows dt where the flight is built, so a dt changed later (a sweep's
    # grid, an override of a saved scenario) is followed too.
    from swarmfly.sim.runner import make_stack

    base = sim.load_config("paper-static-goal", {"duration": 0.5})
    assert "nominal_period" not in base.stack and "nominal_period" not in base.to_toml()
    later = sim.SimConfig.from_dict(sim.apply_overrides(base.to_dict(), {"dt": 0.01}))
    for cfg in (sim.load_config("paper-static-goal", {"dt": 0.01, "duration": 0.5}), later):
        log = sim.Simulation(cfg, seed=0).run()
        v = log["v_cmd"][0]
        a_max = cfg.stack["flocking"]["a_max"]
        first = np.linalg.norm(v[0] - log["v"][0, 0], axis=-1) / 0.01
        steps = np.linalg.norm(np.diff(v, axis=0), axis=-1) / 0.01
        assert steps.max() <= a_max * (1 + 1e-9) and first.max() < 2 * a_max, first
    given = sim.load_config("paper-static-goal", {"dt": 0.01, "stack.nominal_period": 0.2})
    assert given.stack["nominal_period"] == 0.2  # a value given is kept
    assert make_stack(later).params.nominal_period == 0.01


def test_neighbour_nees_says_what_the_log_lacks():
    log = sim.Simulation(_short(duration=1.0), seed=0).run()
    with pytest.raises(ValueError, match=r"^neighbour_nees: the log has no tracks: run with"):
        log.neighbour_nees()
    cfg = _short(duration=1.0, **{"log.tracks": True})

    class NoCovariance(TrackingStandIn):
        track_covariance = None  # a stack with tracks but no covariances

    s = sim.Simulation(cfg, seed=0, stack=StandIn(1, 6))
    s.stack = NoCovariance(1, 6, s.world)
    log = s.run()
    with pytest.raises(ValueError, match=r"^neighbour_nees: the log has tracks but no track"):
        log.neighbour_nees()


def test_track_errors_survive_the_saved_log_and_say_what_they_lack(tmp_path):
    cfg = sim.load_config(
        "paper-static-goal", {"duration": 3.0, "log.tracks": True, "log.tracks_every": 1}
    )
    log = sim.Simulation(cfg, seed=0).run()
    te = log.track_errors()
    # The velocity error is the controller's: (track - own estimate) - true relative. The
    # own estimate is off the truth by its own error, so swapping in the true own velocity
    # must change the error by exactly that.
    k = np.searchsorted(log["t"], te["t"] - 1e-9)
    own_err = log["v_est"][te["world"], k, te["agent"]] - log["v"][te["world"], k, te["agent"]]
    truth_based = (log["trk_x"][:, 2:4] - log["v"][te["world"], k, te["agent"]]) - log[
        "trk_true_rel"
    ][:, 2:4]
    assert np.allclose(te["v_error"], truth_based - own_err, atol=1e-12)
    assert np.isfinite(te["v_nees"]).all() and 0.1 < te["v_nees"].mean() < 50.0
    back = sim.SimLog.load(log.save(tmp_path / "run")[0])
    for key, v in te.items():
        assert np.array_equal(back.track_errors()[key], v, equal_nan=True), key
    # A log saved before the own velocities were recorded: positions still, velocities NaN.
    old = sim.SimLog(config=cfg, seed=0, arrays=dict(log.arrays), n_steps=cfg.n_steps)
    del old.arrays["trk_v_est"]
    te_old = old.track_errors()
    assert np.array_equal(te_old["p_nees"], te["p_nees"]) and np.isnan(te_old["v_nees"]).all()
    # Recorded but no track at any record (nothing in range): empty, not an error.
    none = sim.load_config(
        "paper-static-goal", {"duration": 1.0, "log.tracks": True, "uvdar.max_range": 1.5}
    )
    te_none = sim.Simulation(none, seed=0).run().track_errors()
    assert te_none["t"].shape == (0,) and te_none["v_error"].shape == (0, 2)


def _run_quick(script: str, out) -> str:
    """stdout of ``experiments/<script> --quick --no-progress --out <out>`` (must succeed)."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "experiments" / script
    args = [sys.executable, str(path), "--quick", "--no-progress", "--out", str(out)]
    return subprocess.run(args, capture_output=True, text=True, check=True).stdout


def test_track_errors_experiment_quick_mode_writes_its_table_and_plot(tmp_path):
    stdout = _run_quick("track_errors.py", tmp_path)
    assert "(0, 1] s" in stdout and "(5, end] s" in stdout
    table = __import__("pandas").read_csv(tmp_path / "track_errors.csv")
    assert len(table) == 8 and set(table["comm"]) == {True, False}
    assert (tmp_path / "track_errors.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "preset, comm",
    [("paper-static-goal", True), ("paper-static-goal", False), ("paper-interception", False)],
)
def test_frames_pass_the_stack_validation_and_skipping_it_changes_nothing(preset, comm):
    cfg = _short(preset, duration=4.0, n_worlds=2, **{"comm.enabled": comm})
    # every frame through SensorFrame's checks, and the default (no Python checks)
    a = sim.Simulation(cfg, seed=2, validate_frames=True).run()
    b = sim.Simulation(cfg, seed=2).run()
    for k in a.arrays:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


def test_stack_table_reaches_the_stack_params():
    cfg = _short(**{"stack.flocking.d_des": 15.0, "stack.imu_sigma": 0.7})
    st = sim.make_stack(cfg)
    assert st.params.flocking.d_des == 15.0 and st.params.imu_sigma == 0.7
    with pytest.raises(KeyError, match=r"stack\.flocking\.nope"):
        sim.make_stack(_short(**{"stack.flocking.nope": 1.0}))
    with pytest.raises(KeyError, match=r"stack\.bogus"):
        sim.make_stack(_short(**{"stack.bogus": 1.0}))


def test_flagship_experiment_quick_mode_writes_its_plots(tmp_path):
    stdout = _run_quick("flagship.py", tmp_path)
    assert "paper T.II" in stdout and "sigma_d" in stdout
    for name in ("flagship_trajectories.png", "flagship_cvr.png"):
        assert (tmp_path / name).stat().st_size > 10_000
        assert str(tmp_path / name) in stdout


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.nan, "n_neighbours: must be whole numbers in"),  # had been logged as -2**31
        (2.7, "n_neighbours: must be whole numbers in"),  # had been logged as 2
        (-7, "n_neighbours: must be whole numbers in"),
        ("x", "n_neighbours: must be a numeric array"),
    ],
)
def test_a_custom_stack_output_is_checked_before_it_is_logged(bad, match):
    class Bent(StandIn):
        def step(self, f):
            out = super().step(f)
            return dataclasses.replace(out, n_neighbours=np.full((self.B, self.N), bad))

    s = sim.Simulation(_short(duration=1.0), seed=0, stack=Bent(1, 6))
    with pytest.raises(ValueError, match=rf"^stack output {match}"):
        s.step()


def test_make_stack_and_perfect_sensing_name_a_wrong_argument():
    from swarmfly.sim.perfect import PerfectSensing

    cfg = _short(duration=1.0)
    with pytest.raises(ValueError, match=r"^config: must be a SimConfig"):
        sim.make_stack({})
    with pytest.raises(ValueError, match=r"^world: must be a swarmfly\.sim\.World"):
        PerfectSensing(None, cfg)
    world = sim.Simulation(cfg, seed=0).world
    with pytest.raises(ValueError, match=r"^config: must be a SimConfig"):
        PerfectSensing(world, {})


def test_the_usage_docs_recipe_reproduces_log_metrics():
    # docs/usage.md: the metric functions on the logged arrays give log.metrics() once the
    # estimates are compared in frame L and the CVR is masked; run the doc's own lines.
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "usage.md").read_text()
    recipe = text.split("settles there):\n```python\n", 1)[1].split("```", 1)[0]
    log = sim.run("paper-static-goal", seed=0, overrides={"n_worlds": 2})  # reaches the goal
    m = log.metrics()
    lines = recipe.strip().splitlines()
    env = {"log": log, "metrics": M, "np": np}
    exec(lines[0], env)  # p_true_L = ...
    for line in lines[1:]:
        expr, want = line.split("  # == ")
        got = eval(expr, env)
        assert np.array_equal(got, eval(want, {"m": m})), line
    assert len(lines) == 3


def test_saved_files_say_which_period_and_refuse_bad_places(tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    cfg = sim.load_config("paper-static-goal", {"duration": 2.0, "log.every": 7, "mode": "perfect"})
    log = sim.Simulation(cfg, seed=0).run()
    paths = log.save(tmp_path / "run")
    table = pd.read_parquet(paths[2])
    # period is the control period of the row (t = period * dt), not the row index.
    assert sorted(set(table["period"])) == [1, 8, 15, 20]
    np.testing.assert_allclose(table["t"], table["period"] * cfg.dt, rtol=1e-12)
    back = sim.SimLog.load(paths[0])
    assert back.n_steps == cfg.n_steps == log.n_steps
    assert np.isnan(back.real_time_factor) and log.real_time_factor > 0
    with pytest.raises(ValueError, match=r"^out_dir: must not be empty"):
        log.save("")
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match=r"^out_dir: .*f is a file, not a directory"):
        log.save(tmp_path / "f" / "sub")
    log.arrays["seed"] = np.zeros(3)  # load() would read it as the run's seed
    with pytest.raises(ValueError, match=r"^arrays: 'seed' names the run's seed"):
        log.save(tmp_path / "seeded")
    off = sim.load_config("paper-static-goal", {"duration": 0.3, "log.enabled": False})
    with pytest.raises(ValueError, match=r"^log: logging was disabled"):
        sim.Simulation(off, seed=0).run().cvr_mask()
