"""Input checks of the component API: each bad input raises ValueError/KeyError naming its field.

Every case here used to end in a bare pybind11 TypeError, an AttributeError, an IndexError,
a NumPy error or a silently wrong result.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarmfly as sf
import swarmfly.sim as sim

I2 = np.eye(2)


# --------------------------------------------------------------- 1. one (2, 2) covariance


def _single_r_updates() -> list:
    bank = sf.NeighbourBank()
    bank.update_position(1, 0.0, [1.0, 2.0], I2)
    em = sf.EnhancedMrse()
    vm = sf.VelocityMrse()
    return [
        lambda R: bank.update_position(1, 0.1, [1.0, 2.0], R),
        lambda R: bank.update_velocity(1, 0.1, [1.0, 2.0], R),
        lambda R: em.update_position(0.1, [1.0, 2.0], R),
        lambda R: em.update_acceleration(0.1, [1.0, 2.0], R),
        lambda R: vm.update_velocity(0.1, [1.0, 2.0], R),
        lambda R: vm.update_acceleration(0.1, [1.0, 2.0], R),
    ]


@pytest.mark.parametrize("R", [I2[None], np.zeros((0, 2, 2)), np.tile(I2, (3, 1, 1))])
def test_single_covariance_must_be_2x2(R: np.ndarray) -> None:
    for update in _single_r_updates():
        with pytest.raises(ValueError, match=r"^R: must have shape \(2, 2\)"):
            update(R)
    # and a proper (2, 2) one is still applied
    for update in _single_r_updates():
        assert update(I2 * 0.5).status.name == "APPLIED"


# --------------------------------------- 3. params reassigned after construction (to_core)


def _build(cls: type, params: object) -> object:
    return cls(params)


REASSIGNED = [
    (sf.FlockingParams, "k_neighbours", 2.5, sf.FlockingController),
    (sf.FlockingParams, "kp", "x", sf.FlockingController),
    (sf.FlockingParams, "gabriel", "no", sf.FlockingController),
    (sf.FlockingParams, "weight_form", "x", sf.FlockingController),
    (sf.FlockingParams, "weight_form", ["linear"], sf.FlockingController),
    (sf.VasarhelyiParams, "p_rep", "x", sf.VasarhelyiController),
    (sf.EnhancedMrseParams, "tau", "x", sf.EnhancedMrse),
    (sf.EnhancedMrseParams, "velocity_from_acceleration", "no", sf.EnhancedMrse),
    (sf.VelocityMrseParams, "baseline", "x", sf.VelocityMrse),
    (sf.AdaptiveFusionParams, "rate", "x", sf.AdaptiveFusion),
    (sf.NeighbourFilterParams, "timeout", "x", sf.NeighbourBank),
    (sf.VelocityEstimatorParams, "q1", "x", lambda p: sf.VelocityEstimator(p, 1)),
    (sf.VelocityEstimatorParams, "self_id", 2**70, lambda p: sf.VelocityEstimator(p, 1)),
    (sf.StackParams, "imu_sigma", "x", lambda p: sf.OnboardStack(1, 1, p)),
    (sf.StackParams, "fuse_vio", "no", lambda p: sf.OnboardStack(1, 1, p)),
]


@pytest.mark.parametrize(("cls", "name", "value", "build"), REASSIGNED)
def test_reassigned_field_is_rechecked_at_to_core(
    cls: type, name: str, value: object, build: object
) -> None:
    p = cls()
    setattr(p, name, value)
    with pytest.raises(ValueError, match=f"^{name}: "):
        p.to_core()
    with pytest.raises(ValueError, match=f"^{name}: "):
        build(p)  # type: ignore[operator]


def test_nested_reassigned_field_is_rechecked() -> None:
    p = sf.StackParams()
    p.flocking.kp = "x"
    with pytest.raises(ValueError, match=r"^kp: "):
        sf.OnboardStack(1, 1, p)
    p = sf.VelocityEstimatorParams()
    p.flocking.k_neighbours = 2.5
    with pytest.raises(ValueError, match=r"^k_neighbours: "):
        sf.VelocityEstimator(p, 1)


def test_unhashable_choice_names_field() -> None:
    with pytest.raises(ValueError, match=r"^weight_form: "):
        sf.FlockingParams(weight_form=["linear"])  # type: ignore[arg-type]


def test_reassigned_sim_params_are_rechecked() -> None:
    from swarmfly.sim.sensors import ImuParams
    from swarmfly.sim.world import DynamicsParams

    p = ImuParams()
    p.rate_hz = "x"  # type: ignore[assignment]
    with pytest.raises(ValueError, match=r"^imu.rate_hz: "):
        p.to_core()
    d = DynamicsParams()
    d.substeps = 1.5  # type: ignore[assignment]
    with pytest.raises(ValueError, match=r"^dynamics.substeps: "):
        d.to_core()


def test_valid_params_survive_the_recheck() -> None:
    # re-running the checks must not change valid values (idempotent)
    p = sf.StackParams()
    p.to_core()
    p.to_core()
    assert p.flocking == sf.FlockingParams() and p.velocity.focal_rule == "paper"
    assert isinstance(p.flocking.k_neighbours, int) and p.flocking.weight_form == "von_mises"


# ------------------------------------------------------------------ 2. focal_rule


@pytest.mark.parametrize("rule", ["papr", "Paper", ["paper"], None])
def test_focal_rule_is_refused_by_name(rule: object) -> None:
    with pytest.raises(ValueError, match=r"^focal_rule: "):
        sf.VelocityEstimatorParams(focal_rule=rule)  # type: ignore[arg-type]
    p = sf.VelocityEstimatorParams()
    p.focal_rule = rule  # type: ignore[assignment]
    with pytest.raises(ValueError, match=r"^focal_rule: "):
        sf.VelocityEstimator(p, 1)
    s = sf.StackParams()
    s.velocity.focal_rule = rule  # type: ignore[assignment]
    with pytest.raises(ValueError, match=r"^focal_rule: "):
        sf.OnboardStack(1, 1, s)


def test_focal_rule_maps_to_its_core_rule() -> None:
    for name, core in (("paper", "Paper"), ("candidate", "Candidate")):
        p = sf.VelocityEstimatorParams(focal_rule=name)
        assert p.to_core().focal_rule == getattr(sf._core.FocalRule, core)


# ------------------------------------------------------------------ 4. params=None


@pytest.mark.parametrize("params", [None, sf.VasarhelyiParams(), {"kp": 0.4}])
def test_module_functions_need_flocking_params(params: object) -> None:
    calls = [
        lambda: sf.group_speed(params, 1.0),  # type: ignore[arg-type]
        lambda: sf.neighbour_weights(params, [0.1], 0.0),  # type: ignore[arg-type]
        lambda: sf.select_neighbours(params, [[10.0, 0.0]]),  # type: ignore[arg-type]
        lambda: sf.limit_acceleration(params, [[0.0, 0.0]], [[1.0, 0.0]], 0.1),  # type: ignore[arg-type]
    ]
    for call in calls:
        with pytest.raises(ValueError, match=r"^params: must be a FlockingParams"):
            call()


def test_estimate_desired_velocity_needs_its_params() -> None:
    args = ([1], [[13.0, 0.0]], [[0.0, 0.0]], [I2 * 0.1], 0, [0.0, 0.0], [100.0, 0.0])
    for bad in (None, sf.FlockingParams()):
        with pytest.raises(ValueError, match=r"^params: must be a VelocityEstimatorParams"):
            sf.estimate_desired_velocity(bad, *args)  # type: ignore[arg-type]
    v_d, _, _ = sf.estimate_desired_velocity(sf.VelocityEstimatorParams(), *args)
    assert np.all(np.isfinite(v_d))


# ------------------------------------------------------- 5. p of self_position_from_neighbours


def test_self_position_needs_p() -> None:
    with pytest.raises(ValueError, match=r"^p: "):
        sf.self_position_from_neighbours(None, [[10.0, 0.0]], [I2])  # type: ignore[arg-type]
    # with p given, x^U = p - z
    out = sf.self_position_from_neighbours([[3.0, 1.0]], [[10.0, 0.0]], [I2])
    assert out is not None
    np.testing.assert_allclose(out.z, [-7.0, 1.0])


# --------------------------------------------------- 6. duplicate ids in one MRSE update


@pytest.mark.parametrize("ids", [[1, 1], [4, 2, 4], [0, 7, 7]])
def test_mrse_refuses_duplicate_ids(ids: list[int]) -> None:
    k = len(ids)
    z = np.arange(2 * k, dtype=float).reshape(k, 2) + 1.0
    R = np.tile(I2 * 0.01, (k, 1, 1))
    second = next(j for j in range(k) if ids[j] in ids[:j])
    for f in (sf.VelocityMrse(), sf.EnhancedMrse()):
        x_before = f.state.copy()
        with pytest.raises(
            ValueError, match=rf"^ids: duplicate id {ids[second]} at index {second}"
        ):
            f.update_neighbours(0.1, z, R, p=np.zeros((k, 2)), v=np.zeros((k, 2)), ids=ids)
        np.testing.assert_array_equal(f.state, x_before)
    # distinct ids are still applied
    f = sf.VelocityMrse()
    f.update_neighbours(0.1, z, R, v=np.zeros((k, 2)), ids=list(range(k)))
    assert (
        f.update_neighbours(0.8, z + 0.7, R, v=np.zeros((k, 2)), ids=list(range(k))).status.name
        == "APPLIED"
    )


# ---------------------------------------------------------------- 7. TuningLog.rows_of


def _linear_log(n_runs: int = 3, n_steps: int = 5) -> tuple[sf.TuningLog, np.ndarray]:
    return sf.simulate_linear_runs(
        [0.01] * 6, [0.25, 0.25], n_runs=n_runs, n_steps=n_steps, rng=np.random.default_rng(3)
    )


@pytest.mark.parametrize("runs", [[-1], [99], [3], [], [0, 3]])
def test_rows_of_checks_runs_like_select(runs: list[int]) -> None:
    log, _ = _linear_log()
    for method in (log.select, log.rows_of):
        with pytest.raises(ValueError, match=r"^runs: indices must lie in \[0, 3\)"):
            method(runs)


def test_rows_of_gives_the_rows_select_takes() -> None:
    log, truth = _linear_log()
    rows = log.rows_of([2, 0])
    np.testing.assert_array_equal(rows, np.r_[10:15, 0:5])
    np.testing.assert_array_equal(log.select([2, 0]).t, log.t[rows])
    assert truth[rows].shape == (10, 6)


# ------------------------------------------------------- 8. burn_in of evaluate_consistency


def test_evaluate_consistency_refuses_burn_in_past_every_run() -> None:
    log, truth = _linear_log(n_runs=3, n_steps=5)
    p = sf.NoiseParams(process_noise=[0.01] * 6, measurement_noise=[0.25, 0.25])
    for b in (5, 1000):
        for tr in (truth, None):
            with pytest.raises(ValueError, match=r"^burn_in: no run has a step after"):
                sf.evaluate_consistency(log, tr, p, burn_in=b)
    with pytest.raises(ValueError, match=r"^burn_in: no run has a step after"):
        sf.tune_neighbour_filter(log, truth, p, burn_in=1000)
    # one step left after the burn-in: finite statistics
    stats = sf.evaluate_consistency(log, truth, p, burn_in=4)
    assert np.isfinite(stats.nees_mean)


# ---------------------------------------------------------------- 9. unnamed errors


def test_simulate_linear_runs_needs_a_generator() -> None:
    for rng in (None, 7, np.random.RandomState(0)):
        with pytest.raises(ValueError, match=r"^rng: must be a numpy.random.Generator"):
            sf.simulate_linear_runs(
                [0.01] * 6,
                [0.25, 0.25],
                n_runs=1,
                n_steps=2,
                rng=rng,  # type: ignore[arg-type]
            )


@pytest.mark.parametrize(
    ("q", "r", "name"),
    [("x", 1.0, "q"), (1.0, "x", "r"), (0.0, 1.0, "q"), (1.0, np.nan, "r"), (1.0, -2.0, "r")],
)
def test_noise_scaled_checks_its_factors(q: object, r: object, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}: "):
        sf.NoiseParams().scaled(q, r)  # type: ignore[arg-type]
    s = sf.NoiseParams().scaled(2.0, 3.0)
    np.testing.assert_allclose(s.process_noise, 2.0 * sf.NoiseParams().process_noise)
    np.testing.assert_allclose(s.measurement_noise, 3.0 * np.ones((3, 2)))


def _run(m: int = 3, **extra: object) -> dict:
    return {"t": np.arange(m) * 0.1, "kind": np.zeros(m, int), "z": np.zeros((m, 2)), **extra}


@pytest.mark.parametrize(
    ("runs", "match"),
    [
        (5, r"^logs: must be a sequence of runs"),
        ("ab", r"^logs: must be a sequence of runs"),
        ([_run(R="ab")], r"^logs\[0\]\.R: "),
        ([_run(), _run(u=np.zeros((2, 2)))], r"^logs\[1\]\.u: must have shape \(3, 2\)"),
        ([_run(), _run(kind=["a", "b", "c"])], r"^logs\[1\]\.kind: "),
        ([_run(z=np.zeros((3, 3)))], r"^logs\[0\]\.z: must have shape \(3, 2\)"),
        ([_run(x0="abcdef")], r"^logs\[0\]\.x0: "),
    ],
)
def test_from_runs_names_the_run_and_field(runs: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        sf.TuningLog.from_runs(runs)  # type: ignore[arg-type]


def test_from_runs_concatenates_valid_runs() -> None:
    log = sf.TuningLog.from_runs(
        [_run(2, R=np.tile(I2, (2, 1, 1))), _run(3, R=np.tile(I2, (3, 1, 1)))]
    )
    assert log.n_runs == 2 and len(log) == 5
    np.testing.assert_array_equal(log.offsets, [0, 2, 5])


def test_sensor_frame_blank_names_goal_l() -> None:
    for goal in ("x", [1.0, 2.0, 3.0], [["a", "b"]]):
        with pytest.raises(ValueError, match=r"^goal_L: "):
            sf.SensorFrame.blank(0.1, 1, 3, goal_L=goal)
    f = sf.SensorFrame.blank(0.1, 1, 3, goal_L=[5.0, 6.0])
    np.testing.assert_array_equal(f.goal_L, np.broadcast_to([5.0, 6.0], (1, 3, 2)))


@pytest.mark.parametrize("truth", ["abc", b"abc", 5, [np.zeros((5, 6)), "x", np.zeros((5, 6))]])
def test_truth_must_be_arrays(truth: object) -> None:
    log, _ = _linear_log(n_runs=3, n_steps=5)
    p = sf.NoiseParams(process_noise=[0.01] * 6, measurement_noise=[0.25, 0.25])
    with pytest.raises(ValueError, match=r"^truth(\[1\])?: must be"):
        sf.tune_neighbour_filter(log, truth, p)
    with pytest.raises(ValueError, match=r"^truth(\[1\])?: must be"):
        sf.evaluate_consistency(log, truth, p)


# ------------------------------------------------- 10. experiment scripts: argparse checks

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.mark.parametrize(
    ("script", "args", "says"),
    [
        ("filter_bank_demo.py", ["--runs", "0"], "--runs: must be"),
        ("filter_bank_demo.py", ["--seed", "-1"], "--seed: must be"),
        ("identify_velocity_model.py", ["--short", "--tau", "0"], "--tau: must be"),
        ("identify_velocity_model.py", ["--short", "--dt", "-0.1"], "--dt: must be"),
        ("identify_velocity_model.py", ["--short", "--dt", "nan"], "--dt: must be"),
        (
            "identify_velocity_model.py",
            ["--short", "--disturbance", "-1"],
            "--disturbance: must be",
        ),
        ("identify_velocity_model.py", ["--short", "--seed", "-1"], "--seed: must be"),
        ("tune_filters.py", ["--quick", "--seed", "-1"], "--seed: must be"),
        # a plant no fit can see: --dt 50 outlasted the profiles, 1e-9 asked for 559 GiB
        ("identify_velocity_model.py", ["--short", "--dt", "50"], "--dt: must be"),
        ("identify_velocity_model.py", ["--short", "--dt", "1e-9"], "--dt: must be"),
        (
            "identify_velocity_model.py",
            ["--short", "--disturbance", "1e200"],
            "--disturbance: must be",
        ),
        # a file at --out had failed after the runs (tune_filters: 11 s in), with a traceback
        ("flagship.py", ["--seeds", "3-1"], "--seeds: expected"),
        ("flagship.py", ["--out", "a_file"], "--out: "),
        ("tune_filters.py", ["--quick", "--out", "a_file"], "--out: "),
        ("table2_sensitivity.py", ["--out", "a_file"], "--out: "),
        ("table2_sensitivity.py", ["--seeds", "x"], "--seeds: expected"),
        ("table2_sensitivity.py", ["--worlds", "0"], "--worlds: must be"),
        ("table2_sensitivity.py", ["--workers", "0"], "--workers: must be"),
        ("track_errors.py", ["--out", "a_file"], "--out: "),
        ("track_errors.py", ["--seeds", "x"], "--seeds: expected"),
        ("track_errors.py", ["--worlds", "0"], "--worlds: must be"),
        ("track_errors.py", ["--preset", "nosuch"], "--preset: preset 'nosuch': unknown"),
    ],
)
def test_experiment_options_are_checked_by_argparse(
    script: str, args: list[str], says: str, tmp_path: Path
) -> None:
    (tmp_path / "a_file").write_text("")  # a file where an --out directory is asked for
    out = subprocess.run(
        [sys.executable, str(EXPERIMENTS / script), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    assert f"error: {says}" in out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""


@pytest.mark.parametrize("script", ["build_model_doc.py", "gen_stubs.py", "make_notebooks.py"])
def test_a_mistyped_script_flag_rewrites_nothing(script: str) -> None:
    # Every flag but --check had been ignored: --chek or --help rewrote the file.
    root = EXPERIMENTS.parent
    tracked = [root / "docs" / "model.md", root / "swarmfly" / "_core.pyi"]
    tracked += sorted((root / "notebooks").glob("*.ipynb"))
    before = {p: p.stat().st_mtime_ns for p in tracked}
    out = subprocess.run(
        [sys.executable, str(root / "scripts" / script), "--chek"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "unrecognized arguments: --chek" in out.stderr
    assert {p: p.stat().st_mtime_ns for p in tracked} == before


# ---------------------------------------------------------------- 11. negative time


def _estimator_step(est: sf.VelocityEstimator, t: float) -> sf.VelocityEstimates:
    return est.step(
        t,
        obs_agent=[0],
        obs_id=[1],
        obs_p=[[13.0, 0.0]],
        obs_v=[[0.0, 0.0]],
        obs_p_cov=[I2 * 0.25],
        v_self=[[0.0, 0.0]],
        goal_rel=[[100.0, 0.0]],
    )


@pytest.mark.parametrize("t", [-1.0, -1e-9])
def test_negative_time_is_refused_everywhere(t: float) -> None:
    est = sf.VelocityEstimator(sf.VelocityEstimatorParams(), 1)
    with pytest.raises(ValueError, match=r"^t: must be >= 0"):
        _estimator_step(est, t)
    assert est.ids(0) == []  # nothing was stored
    assert _estimator_step(est, 0.0).v.shape == (1, 2)
    with pytest.raises(ValueError, match=r"^t: must be >= 0"):
        sf.SensorFrame.blank(t, 1, 2)
    stack = sf.OnboardStack(1, 2)
    frame = sf.SensorFrame.blank(0.1, 1, 2, goal_L=[50.0, 0.0])
    frame.t = t
    with pytest.raises(ValueError, match=r"^t: must be >= 0"):
        stack.step(frame)
    assert stack.time == 0.0
    # the components that already refused it, for comparison
    for call in (
        lambda: sf.NeighbourBank().predict(t),
        lambda: sf.EnhancedMrse().predict(t),
        lambda: sf.EnhancedMrse(t0=t),
    ):
        with pytest.raises(ValueError, match=r"^t0?: must be >= 0"):
            call()


# ------------------------------------------- positive semi-definite position covariances


def _psd_entries() -> list:
    """Every entry that takes a stack of (2, 2) position covariances of observed UAVs (a zero
    one allowed), as (name of the array, call on two covariances)."""
    p = np.array([[13.0, 0.0], [0.0, 13.0]])
    v = np.zeros((2, 2))
    ve = sf.VelocityEstimator(sf.VelocityEstimatorParams(), 1)
    fc = sf.FlockingController(sf.FlockingParams())
    return [
        ("obs_cov", lambda c: sf.select_neighbours(sf.FlockingParams(), p, c)),
        ("obs_cov", lambda c: fc.command([0, 0], p, v, c, goal_rel=[[50.0, 0.0]])),
        (
            "obs_p_cov",
            lambda c: sf.estimate_desired_velocity(
                sf.VelocityEstimatorParams(), [1, 2], p, v, c, 0, [0.0, 0.0], [50.0, 0.0]
            ),
        ),
        (
            "obs_p_cov",
            lambda c: ve.step(0.1, [0, 0], [1, 2], p, v, c, [[0.0, 0.0]], [[50.0, 0.0]]),
        ),
        ("p_cov", lambda c: sf.self_position_from_neighbours(p, p, np.tile(I2, (2, 1, 1)), c)),
    ]


@pytest.mark.parametrize(
    "bad",
    [
        [[1.0, 0.5], [0.2, 1.0]],  # not symmetric
        [[-1.0, 0.0], [0.0, 1.0]],  # negative variance
        [[1.0, 2.0], [2.0, 1.0]],  # indefinite
        [[1e200, 0.0], [0.0, 1.0]],  # beyond the magnitude bound
    ],
)
def test_position_covariances_are_checked_alike_naming_the_array_and_row(bad) -> None:
    # One check (as_psd_covariances) for every entry: the message names the argument the
    # caller passed and the row, where the core would name its own row field (obs[1].p_cov).
    for name, call in _psd_entries():
        call(np.zeros((2, 2, 2)))  # exact positions are fine
        c = np.stack([I2, np.asarray(bad)])
        with pytest.raises(ValueError, match=rf"^{name}: must be .*(row 1|index \(1,)"):
            call(c)


#: The core objects of the bounds below, as a Python user reaches them.
CORE = {
    "stack": lambda: sf.StackParams().to_core(),
    "velocity": lambda: sf.VelocityEstimatorParams().to_core(),
    "flocking": lambda: sf.FlockingParams().to_core(),
    "vasarhelyi": lambda: sf.VasarhelyiParams().to_core(),
    "tuning": lambda: sf.TuningOptions().to_core("nees"),
    "imu": lambda: sim.ImuParams().to_core(),
    "vio": lambda: sim.VioParams().to_core(),
}


@pytest.mark.parametrize(
    "core,field,value,message",
    [
        ("stack", "imu_sigma", 1e16, r"^imu_sigma: must be <= 1e15"),
        ("stack", "comm_velocity_sigma", 1e16, r"^comm_velocity_sigma: must be <= 1e15"),
        ("stack", "nominal_period", 2e10, r"^nominal_period: must be <= 1e10 s"),
        ("velocity", "dt_model", 2e10, r"^dt_model: .*1e10"),
        ("velocity", "max_gap", 2e10, r"^max_gap: .*1e10"),
        ("velocity", "model_sigma", 1e16, r"^model_sigma: must be <= 1e15"),
        ("velocity", "initial_sigma", 1e16, r"^initial_sigma: must be <= 1e15"),
        ("flocking", "kp", 1e151, r"^kp: must be <= 1e150"),
        ("vasarhelyi", "v_flock", 1e300, r"^v_flock: must be at most 1e150"),
        ("vasarhelyi", "r0_frict", -1e300, r"^r0_frict: must be at most 1e150"),
        ("tuning", "log_upper", 70.0, r"^log_upper: must be <= log\(1e30\)"),
        # the Python dataclasses' sensor bounds, on the core side too (had been Python only)
        ("imu", "noise_density", 11.0, r"^imu\.noise_density: must be <= 10, got 11$"),
        ("imu", "bias_random_walk", 2.0, r"^imu\.bias_random_walk: must be <= 1, got 2$"),
        ("imu", "bias_initial_sigma", 11.0, r"^imu\.bias_initial_sigma: must be <= 10, got"),
        ("vio", "vel_noise", 12.5, r"^vio\.vel_noise: must be <= 10, got 12.5$"),
        ("vio", "acc_noise", 11.0, r"^vio\.acc_noise: must be <= 10, got 11$"),
        ("vio", "bias_rw", 2.0, r"^vio\.bias_rw: must be <= 1, got 2$"),
        ("vio", "quality_floor", 1e-4, r"^vio\.quality_floor: must be >= 0\.001, got"),
        ("vio", "quality_floor", 2.0, r"^vio\.quality_floor: must be <= 1, got 2$"),
        ("vio", "min_features", 300, r"^vio\.min_features: must be <= vio\.max_features \(200\)"),
    ],
)
def test_core_objects_refuse_values_past_their_bounds(core, field, value, message) -> None:
    """The core's own checks, for C++ users and for core objects changed after
    construction: the Python dataclasses refuse these first, so only this reaches them."""
    core = CORE[core]()
    core.validate()  # the defaults pass
    setattr(core, field, value)
    with pytest.raises(ValueError, match=message):
        core.validate()


@pytest.mark.parametrize(
    "build,core,field",
    [
        (sf.VelocityEstimatorParams, "velocity", "dt_model"),
        (sf.VelocityEstimatorParams, "velocity", "max_gap"),
        (sf.StackParams, "stack", "nominal_period"),
    ],
)
def test_a_period_past_its_bound_gets_the_same_words_on_both_sides(build, core, field) -> None:
    """The Python dataclass and the core refuse a period past 1e10 s with one message (the
    Python side had dropped the unit: "<= 1e10 (the filters' time bound)"). The value
    itself is printed by each side's own number format (20000000000.0 / 20000000000)."""
    with pytest.raises(ValueError) as py:
        build(**{field: 2e10})
    obj = CORE[core]()
    setattr(obj, field, 2e10)
    with pytest.raises(ValueError) as cpp:
        obj.validate()
    said = [str(e.value).split(", got ")[0] for e in (py, cpp)]
    assert said[0] == said[1] == f"{field}: must be <= 1e10 s (the filters' time bound)"


def test_python_side_bounds_of_the_tuner_and_the_baseline() -> None:
    # evaluate_consistency had returned NEES 1e-159 and NIS 0 for process_noise 1e160
    with pytest.raises(ValueError, match=r"^process_noise: entries must be at most 1e30"):
        sf.NoiseParams(process_noise=np.full(6, 1e160))
    with pytest.raises(ValueError, match=r"^measurement_noise: entries must be at most 1e30"):
        sf.NoiseParams(measurement_noise=[1e31, 1.0])
    # VasarhelyiParams(v_flock=1e300) had given a zero command
    with pytest.raises(ValueError, match=r"^v_flock: must be <= 1e150"):
        sf.VasarhelyiParams(v_flock=1e300, v_max=1e300)


# ----------------------------------------- 12. parameters are taken when the core is built

BUILT = [
    (lambda p: sf.FlockingController(p), sf.FlockingParams, "kp", 0.0),
    (lambda p: sf.VasarhelyiController(p), sf.VasarhelyiParams, "v_flock", 1.0),
    (lambda p: sf.NeighbourBank(p), sf.NeighbourFilterParams, "timeout", 9.0),
    (lambda p: sf.EnhancedMrse(p), sf.EnhancedMrseParams, "tau", 0.9),
    (lambda p: sf.VelocityMrse(p), sf.VelocityMrseParams, "baseline", 0.9),
    (lambda p: sf.AdaptiveFusion(p), sf.AdaptiveFusionParams, "max_features", 1000.0),
    (lambda p: sf.VelocityEstimator(p, 2), sf.VelocityEstimatorParams, "model_sigma", 0.9),
    (lambda p: sf.OnboardStack(1, 2, p), sf.StackParams, "imu_sigma", 0.9),
]


@pytest.mark.parametrize(("make", "cls", "field", "value"), BUILT)
def test_params_are_a_copy_of_what_the_core_was_built_with(make, cls, field, value) -> None:
    # They had been the caller's own object: a change to it, or to obj.params, was
    # silently ignored by the core while repr showed it (after params.max_features = 1000
    # the fusion still refused a count of 500 "> C_f = 200").
    p = cls()
    obj = make(p)
    built = getattr(p, field)
    setattr(p, field, value)  # the caller's dataclass: not the object's
    assert getattr(obj.params, field) == built
    q = obj.params
    setattr(q, field, value)  # a copy, every time
    assert getattr(obj.params, field) == built and obj.params is not obj.params
    shown = repr(obj)
    if "Params(" in shown:  # the objects whose repr shows their parameters show the built ones
        assert f"{field}={built!r}" in shown and f"{field}={value!r}" not in shown
    with pytest.raises(AttributeError):
        obj.params = cls()


def test_limit_acceleration_checks_a_reassigned_a_max() -> None:
    # a_max = -3 had turned the limited command around ([[-0.3, 0]] for a command of +5)
    p = sf.FlockingParams()
    p.a_max = -3.0
    with pytest.raises(ValueError, match=r"^a_max: "):
        sf.limit_acceleration(p, [[0.0, 0.0]], [[5.0, 0.0]], 0.1)


def test_audit_mends_of_the_building_blocks(tmp_path) -> None:
    # chi2_interval(1.0) had said "must be <= 1, got 1.0", against the rule it stated
    for p in (1.0, 1.0 - 1e-16, 0.0):
        with pytest.raises(ValueError, match=r"^probability: must lie in \(0, 1\)"):
            sf.chi2_interval(p, 6, 10)
    # a log without its "R" had raised TypeError naming MeasurementLog.__init__
    log = {"t": [0.0], "uav_id": [1], "kind": [0], "z": [[1.0, 2.0]]}
    with pytest.raises(KeyError, match=r"log: missing key 'R'"):
        sf.replay(sf.NeighbourFilterParams(), log)
    # a preferred speed above the speed limit could never be flown (as FlockingParams' v_D)
    with pytest.raises(ValueError, match=r"^v_flock: must be <= v_max \(8\.0\)"):
        sf.VasarhelyiParams(v_flock=10.0)
    core = sf.VasarhelyiParams().to_core()
    core.v_flock = 10.0
    with pytest.raises(ValueError, match=r"^v_flock: must be <= v_max \(8\)"):
        core.validate()
    # the rollout's dt = 1e300 had flown to 6e300 m with a zero final velocity
    ctl = sf.VasarhelyiController()
    p0 = np.zeros((1, 2, 2))
    p0[0, 1, 0] = 10.0
    for name in ("dt", "tau"):
        with pytest.raises(ValueError, match=rf"^{name}: must be <= 1e10 s \(the filters"):
            ctl.rollout(p0, np.zeros_like(p0), np.zeros((1, 2)), steps=2, **{name: 1e300})


# ------------------------------------------------------ 13. what a fuzz of the public API found


def test_a_wrong_shape_is_named_before_any_copy() -> None:
    """A wrong-shaped broadcast view (no memory of its own) had been copied to float64 first:
    MemoryError for 15 GiB instead of the shape."""
    huge = np.broadcast_to([[1.0, 0.0]], (10**9, 2))
    with pytest.raises(ValueError, match=r"^R: must have shape \(2, 2\), got \(1000000000, 2\)"):
        sf.NeighbourBank().update_position(1, 0.0, [1.0, 2.0], huge)
    cov = np.broadcast_to(np.eye(2), (10**9, 2, 2))
    with pytest.raises(
        ValueError, match=r"^R: must have shape \(3, 2, 2\), got \(1000000000, 2, 2\)"
    ):
        sf._validate.as_covariances("R", cov, 3)
    ids = np.broadcast_to(np.int64(1), (10**9, 3))
    with pytest.raises(ValueError, match=r"^uav_id: must have shape \(3,\)"):
        sf._validate.as_int_array("uav_id", ids, (3,))


def test_the_tuning_log_takes_a_copy_and_bounds_its_values() -> None:
    q, r = np.array([0.02, 0.05, 0.1, 0.2, 1.0, 0.5]), np.array([0.25, 0.09])
    log, truth = sf.simulate_linear_runs(q, r, n_runs=3, n_steps=30, rng=np.random.default_rng(7))
    # R of a row without a measurement is replaced: in the log's copy, not the caller's
    R = log.R.copy()
    R[3] = 5.0 * np.eye(2)
    kind = log.kind.copy()
    kind[3] = -1
    mine = R.copy()
    tl = sf.TuningLog(t=log.t, run=log.run, kind=kind, z=log.z, R=R)
    assert np.array_equal(R, mine) and tl.R is not R
    R.setflags(write=False)  # a read-only array is a valid input
    sf.TuningLog(t=log.t, run=log.run, kind=kind, z=log.z, R=R)
    # 1e300 had given NEES / NIS inf
    z = log.z.copy()
    z[4, 1] = 1e300
    with pytest.raises(ValueError, match=r"^z: row 4 must be at most 1e150 in magnitude"):
        sf.TuningLog(t=log.t, run=log.run, kind=log.kind, z=z)
    tr = truth.copy()
    tr[20, 0] = 1e300
    with pytest.raises(ValueError, match=r"^truth: must be finite and at most 1e150"):
        sf.evaluate_consistency(log, tr, sf.NoiseParams(), burn_in=2)
    with pytest.raises(ValueError, match=r"^err: must be at most 1e150 in magnitude, entry \(0,\)"):
        sf.metrics.nees(np.array([[1e300, 0.0]]), np.eye(2)[None])
    # the argument's own name
    with pytest.raises(ValueError, match=r"^params: must be a NoiseParams"):
        sf.evaluate_consistency(log, truth, None)


def test_the_world_and_the_reference_sensor_models_check_their_inputs() -> None:
    rng = np.random.default_rng(0)
    w = sim.World(1, 3, sim.DynamicsParams(), sim.FormationParams(), sim.GoalParams(), rng)
    h = np.zeros((1, 3))
    for v, dt, field in ((1e300, 0.1, "v_cmd"), (1.0, 1e300, "dt"), (1.0, True, "dt")):
        with pytest.raises(ValueError, match=rf"^{field}: "):
            w.step(np.full((1, 3, 2), v), h, dt)  # 1e300 had flown the UAVs to 5e299 m
    nan = np.full((1, 3, 2), np.nan)
    imu = sim.Imu(sim.ImuParams(), 1, 3, rng)
    vio = sim.Vio(sim.VioParams(), 1, 3, rng)
    comm = sim.Comm(sim.CommParams(enabled=True), 1, 3, rng)
    z3 = np.zeros((1, 3, 2))
    unset = sim.VioParams()
    unset.capacity = None  # after construction: the ground preset no longer fills it
    calls = [
        ("vio.capacity", lambda: sim.Vio(unset, 1, 3, rng)),  # had been TypeError from min()
        ("acc_true", lambda: imu.measure(nan, 0.1)),  # had returned NaN
        ("dt", lambda: imu.measure(z3, float("inf"))),  # had raised OverflowError
        ("acc_true", lambda: imu.measure([[0.0, 0.0]], 0.1)),  # had raised AttributeError
        ("v_true", lambda: vio.step(z3, nan, z3, 0.1)),
        ("dt", lambda: vio.step(z3, z3, z3, 2.0**70)),
        ("a_true", lambda: vio.step(z3, z3, np.zeros((1, 2, 2)), 0.1)),  # had been IndexError
        ("p", lambda: comm.step(0.0, 0.1, np.zeros((2, 3, 2)), z3)),  # had been IndexError
        ("t", lambda: comm.step(0.2, 0.1, z3, z3)),
        ("rel", lambda: sim.Uvdar(sim.UvdarParams(), rng).measure([[1e300, 3.0]], [0.0])),
        ("rel", lambda: sim.TargetSensor(sim.TargetSensorParams(), rng).measure(np.zeros(0))),
        ("params", lambda: sim.Imu(None, 1, 3, rng)),
        ("rng", lambda: sim.Vio(sim.VioParams(), 1, 3, 7)),
        ("n_worlds", lambda: sim.Comm(sim.CommParams(), -1, 3, rng)),
        ("n_agents", lambda: sim.Imu(sim.ImuParams(), 10**9, 3, rng)),  # had been MemoryError
        ("n_agents", lambda: sf.VelocityEstimator(sf.VelocityEstimatorParams(), 2**31 - 1)),
    ]
    for field, call in calls:
        with pytest.raises(ValueError, match=rf"^{field}: "):
            call()


def test_odd_values_get_the_fields_name_not_numpys_words() -> None:
    calls = [
        # a 0-d array had raised "TypeError: len() of unsized object"
        ("goal.position", lambda: sim.GoalParams(position=np.array(200.0))),
        # an array's `in` had raised "The truth value of an empty array is ambiguous"
        ("mode", lambda: sf.TuningOptions(mode=np.array([]))),
        ("loss", lambda: sf.TuningOptions(loss=np.array(["none"]))),
        # ragged masks had given NumPy's "inhomogeneous shape" without the argument
        ("mask", lambda: sf.metrics.cvr_mean(np.ones((2, 3)), mask=[[True], [True, False]])),
        ("vio_ok", lambda: sf.SensorFrame.blank(0.1, 1, 2, vio_ok=[[True], [True, False]])),
    ]
    for field, call in calls:
        with pytest.raises(ValueError, match=rf"^{field}: "):
            call()
    # the C++ int's bound, not a range that reads as if a negative count were allowed
    with pytest.raises(ValueError, match=r"^n_worlds: must be an integer at most 2\*\*31 - 1"):
        sim.load_config("paper-static-goal", {"n_worlds": 2**40})
    # 0 / 1 integers are truth values for every bool array, fuse_replay's ok too
    ok = np.array([1, 0, 1])
    dt = np.full(3, 0.1)
    z = np.zeros((3, 2))
    args = (sf.AdaptiveFusionParams(), dt, z, z, z, np.full(3, 100), np.full(3, 1.0))
    a = sf.fuse_replay(*args, np.zeros((3, 6)), ok=ok)
    b = sf.fuse_replay(*args, np.zeros((3, 6)), ok=ok == 1)
    assert np.array_equal(a.lam, b.lam) and a.lam[1] < a.lam[0]  # VIO down in row 1


def test_the_tuner_rules_written_on_both_sides_say_the_same() -> None:
    """NIS mode's nis_weight > 0 and the interval probability's bound are checked by the
    Python options and by the core's (for C++ callers and reassigned fields): one message."""
    cases = [("nis_weight", 0.0, "nis"), ("probability", 0.9999999999999999, "nees")]
    for field, value, mode in cases:
        with pytest.raises(ValueError) as py:
            sf.TuningOptions(mode=mode, **{field: value})
        core = sf.TuningOptions(mode=mode).to_core(mode)
        setattr(core, field, value)
        with pytest.raises(ValueError) as cpp:
            core.validate()
        said = [str(e.value).split(", got ")[0] for e in (py, cpp)]
        assert said[0] == said[1], said
    # a ragged goal pair names its key and entry (np.ndim of it had raised NumPy's words)
    with pytest.raises(ValueError, match=r"^goal\.position"):
        sim.load_config("paper-static-goal", {"goal.position": [1, [2, 3]]})
    # the 0 / 1 test of a bool array runs after its shape: no full-size temporary
    big = np.broadcast_to(np.int64(1), (10**6, 10**5))
    with pytest.raises(ValueError, match=r"^ok: must have shape \(5,\)"):
        sf._validate.as_bool_array("ok", big, (5,))
