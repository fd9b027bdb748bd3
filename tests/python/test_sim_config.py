"""Bad configuration input fails when it enters, as a ValueError/KeyError naming the key.

Each case here was accepted (or failed late, slowly, or with a message naming no key)
before the configuration layer checked it: runaway sensor rates and step counts, bools
passed as numbers, keys the chosen mode never reads, seeds, overrides, files and CLI
paths. The runs are tiny (a few periods of one world).
"""

from __future__ import annotations

import copy
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import swarmfly.sim as sim
from swarmfly import cli, sweep
from swarmfly.sim import config as C
from swarmfly.sim.runner import _LOG_AGENT
from swarmfly.sim.sensors import (
    UVDAR_CAMERA_HZ,
    CommParams,
    TargetSensorParams,
    UvdarParams,
    VioParams,
)
from swarmfly.sim.world import DynamicsParams

PRESET = "paper-static-goal"
TINY = {"duration": 0.3}


def _load(**over):
    return sim.load_config(PRESET, {**TINY, **over})


def _key(k: str) -> str:
    """Regex: the message starts with the dotted key ``k``."""
    return "^" + re.escape(k)


# ----------------------------------------------------------------- 1. rates, steps, memory
@pytest.mark.parametrize(
    ("over", "key"),
    [
        ({"uvdar.rate_hz": 1e9}, "uvdar.rate_hz"),
        ({"uvdar.rate_hz": 1e7}, "uvdar.rate_hz"),
        ({"uvdar.rate_hz": 61.0}, "uvdar.rate_hz"),
        ({"dynamics.substeps": 10**9}, "dynamics.substeps"),
        ({"dynamics.substeps": 1001}, "dynamics.substeps"),
        ({"dt": 1e-9}, "dt"),
        ({"duration": 1e9}, "duration / dt"),
        # few periods, but stamps past the filters' 1e10 s (would fail in the stack's step)
        ({"duration": 2e10, "dt": 1e4}, "duration"),
        # 1.5 periods: refused as not whole (it had loaded, and its second period, ending at
        # 1.3e10 s, failed in the stack's step)
        ({"duration": 1e10, "dt": 1e10 / 1.5}, "duration"),
        ({"duration": 0.25}, "duration"),  # 2.5 periods of 0.1 s: had flown 0.2 s
        # one period's gust draws: 1e5 substeps x 3000 agents x 16 B = 4.5 GiB
        (
            {"dt": 10.0, "duration": 10.0, "dynamics.substeps": 10**5, "n_agents": 3000},
            "dynamics.substeps",
        ),
        # the log: 3000 periods x 20000 agents x 113 B = 6.3 GiB
        ({"duration": 300.0, "n_agents": 20000}, "log"),
    ],
)
def test_runaway_rates_steps_and_arrays_are_refused_at_load(over, key):
    with pytest.raises(ValueError, match=_key(key)) as info:
        _load(**over)
    if key == "log":  # the message says which keys make the log that large
        assert "n_agents 20000" in str(info.value) and "log.every" in str(info.value)


def test_budget_bounds_leave_the_limits_themselves_valid():
    assert _load(**{"uvdar.rate_hz": UVDAR_CAMERA_HZ}).uvdar.rate_hz == 60.0
    assert _load(**{"dynamics.substeps": 1000}).dynamics.substeps == 1000  # 0.1 s / 0.1 ms
    assert _load(dt=C.MIN_STEP, duration=0.01).n_steps == 100
    # logging off: only the period count bounds the run, not the log's size
    cfg = _load(**{"duration": 300.0, "n_agents": 20000, "log.enabled": False})
    assert cfg.n_agents == 20000


def test_log_bytes_per_agent_matches_a_real_log():
    cfg = _load(n_agents=3, **{"mode": "perfect"})
    log = sim.Simulation(cfg, seed=0).run()
    B, T, N = log["lam"].shape
    per_agent = sum(log[name].nbytes for name in _LOG_AGENT) / (B * T * N)
    assert per_agent == C.LOG_BYTES_PER_AGENT


# ----------------------------------------------------------------- 6. bool is not a number
@pytest.mark.parametrize(
    ("key", "what"),
    [
        ("comm.max_range", "a real number"),
        ("target_sensor.max_range", "a real number"),
        ("uvdar.max_range", "a real number"),
        ("stack.imu_sigma", "a real number"),
        ("stack.flocking.kp", "a real number"),
        ("stack.flocking.k_neighbours", "an integer"),
        ("vio.max_features", "an integer"),
        ("n_agents", "an integer"),
    ],
)
def test_bool_is_refused_for_every_number_field(key, what):
    with pytest.raises(ValueError, match=_key(key) + f": must be {what}, got True"):
        _load(**{key: True})


def test_range_fields_reject_bool_when_built_directly_and_keep_inf():
    with pytest.raises(ValueError, match=r"^comm\.max_range: must be a real number, got True"):
        CommParams(max_range=True)
    with pytest.raises(ValueError, match=r"^target_sensor\.max_range: must be a real"):
        TargetSensorParams(max_range=np.True_)
    with pytest.raises(ValueError, match=r"^comm\.max_range: must be > 0"):
        CommParams(max_range=float("nan"))
    assert CommParams().max_range == float("inf") == TargetSensorParams().max_range
    assert CommParams(max_range=60).max_range == 60.0


# ----------------------------------------------------------------- 7. unknown / unread keys
@pytest.mark.parametrize(
    ("over", "exc", "match"),
    [
        ({"stack.foo": 1}, KeyError, r"stack\.foo: unknown key"),
        # an empty part had been looked up as the key "" (": unknown key")
        ({".": 1}, KeyError, r"^'\.: a dotted key with an empty part"),
        ({"stack..kp": 1}, KeyError, r"^'stack\.\.kp: a dotted key with an empty part"),
        ({"stack.flocking.foo": 1}, KeyError, r"stack\.flocking\.foo: unknown key"),
        ({"stack.flocking.kp": -1.0}, ValueError, r"^stack\.flocking\.kp: must be >= 0"),
        ({"stack.bank.timeout": -1.0}, ValueError, r"^stack\.bank\.timeout: must be > 0"),
        ({"control.foo": 1}, ValueError, r'^control: only used when mode = "perfect"'),
        ({"controller": "vasarhelyi"}, ValueError, r'^controller: only used when mode = "perfect"'),
        ({"mode": "perfect", "stack.foo": 1}, ValueError, r'^stack: only used when mode = "stack"'),
        ({"mode": "perfect", "control.foo": 1}, KeyError, r"control\.foo: unknown key"),
        (
            {"mode": "perfect", "controller": "vasarhelyi", "control.kp": 1.0},
            KeyError,
            r"control\.kp: unknown key",  # the Vasarhelyi controller has no kp
        ),
    ],
)
def test_stack_and_control_tables_are_checked_at_load_against_the_mode(over, exc, match):
    with pytest.raises(exc, match=match):
        _load(**over)


def test_presets_and_the_other_mode_still_load():
    for name in sim.list_presets():
        assert sim.load_config(name).mode == "stack"
    cfg = _load(mode="perfect", controller="vasarhelyi")
    assert cfg.controller == "vasarhelyi" and cfg.stack == {}


def test_cli_show_refuses_an_unknown_stack_key(capsys):
    assert cli.main(["show", PRESET, "--set", "stack.foo=1"]) == 2
    err = capsys.readouterr().err
    assert "stack.foo: unknown key" in err and "foo = 1" not in err


# ----------------------------------------------------------------- 8. sweeps
def test_sweep_refuses_seed_in_the_grid_and_cli_repeated_grid_keys(capsys):
    with pytest.raises(ValueError, match=r"^seed: use seeds=, not the grid"):
        sweep.run_sweep(PRESET, {"seed": [5, 6], "duration": [0.3]}, seeds=[0], progress=False)
    argv = ["sweep", PRESET, "--grid", "duration=[0.3]", "--grid", "duration=[0.2]"]
    assert cli.main([*argv, "--seeds", "0", "--backend", "serial", "--quiet"]) == 2
    assert "--grid: duration given twice" in capsys.readouterr().err


# ----------------------------------------------------------------- 9. errors name the key
@pytest.mark.parametrize(
    ("over", "key"),
    [
        ({"dynamics.tau_spread": 1000.0}, "dynamics.tau_spread"),
        ({"uvdar.radial_rel_3": 1e300}, "uvdar.radial_rel_3"),
        ({"uvdar.lateral_rel_3": 1e-300}, "uvdar.lateral_rel_3"),
        ({"uvdar.lateral_abs_2": 1e-20}, "uvdar.lateral_abs_2"),
        ({"uvdar.radial_bias_rel": 1e300}, "uvdar.radial_bias_rel"),
        ({"uvdar.claim_scale": 1e-300}, "uvdar.claim_scale"),
        ({"uvdar.claim_scale": 1e300}, "uvdar.claim_scale"),
        ({"uvdar.max_range": 1e300}, "uvdar.max_range"),
        ({"uvdar.radial_sigma_1": 1e300}, "uvdar.radial_sigma_1"),
        ({"goal.target.speed": 1e300}, "goal.target.speed"),
        ({"goal.target.start": [1e300, 0.0]}, "goal.target.start"),
        ({"goal.position": [1e300, 0.0]}, "goal.position"),
        ({"formation.spacing": 1e300}, "formation.spacing"),
        ({"formation.jitter": 1e300}, "formation.jitter"),
        ({"target_sensor.sigma0": 1e300}, "target_sensor.sigma0"),
        ({"stack.flocking.k_neighbours": 2**40}, "stack.flocking.k_neighbours"),
        ({"vio.min_features": 500}, "vio.min_features"),
        ({"dynamics.gust_sigma": 1e300}, "dynamics.gust_sigma"),
        ({"dynamics.v_max": 1e300}, "dynamics.v_max"),
        ({"dynamics.a_max": 1e300}, "dynamics.a_max"),
        ({"imu.noise_density": 1e300}, "imu.noise_density"),
        ({"imu.bias_random_walk": 2.0}, "imu.bias_random_walk"),
        ({"imu.bias_initial_sigma": 11.0}, "imu.bias_initial_sigma"),
        # at 1e150 the VIO's output overflowed the stack's check, which named vio_v
        ({"vio.vel_noise": 1e150}, "vio.vel_noise"),
        ({"vio.acc_noise": 11.0}, "vio.acc_noise"),
        ({"vio.bias_rw": 2.0}, "vio.bias_rw"),
        ({"vio.quality_floor": 1e-300}, "vio.quality_floor"),
        ({"stack.flocking.weight_kappa": 400.0}, "stack.flocking.weight_kappa"),
        # these had flown, and failed in the runner as "stack output v_cmd: not finite"
        ({"stack.flocking.d_des": 1e300}, "stack.flocking.d_des"),
        ({"stack.imu_sigma": 1e300}, "stack.imu_sigma"),
        ({"stack.velocity.q2": 1e300}, "stack.velocity.q2"),
        ({"stack.velocity.model_sigma": 1e300}, "stack.velocity.model_sigma"),
        ({"stack.nominal_period": 1e300}, "stack.nominal_period"),
        ({"seed": 1.7}, "seed"),
        ({"seed": True}, "seed"),
        ({"seed": -1}, "seed"),
    ],
)
def test_out_of_range_values_name_their_key(over, key):
    with pytest.raises(ValueError, match=_key(key)):
        _load(**over)


def test_documented_bounds_keep_the_defaults_and_named_relations():
    with pytest.raises(ValueError, match=r"^vio\.min_features: must be <= vio\.max_features"):
        VioParams(min_features=500, max_features=200)
    assert VioParams(min_features=200, max_features=200).min_features == 200
    with pytest.raises(ValueError, match=r"^dynamics\.gust_sigma: must be <= 8"):
        DynamicsParams(gust_sigma=8.5)
    assert DynamicsParams(gust_sigma=8.0, tau_spread=1.0).gust_sigma == 8.0
    UvdarParams(claim_scale=0.01, radial_bias_rel=1.0, radial_rel_3=1.0)  # the bounds hold


def test_a_time_constant_that_overflows_names_dynamics_tau():
    cfg = _load(**{"dynamics.tau": 1e308, "dynamics.tau_spread": 1.0, "mode": "perfect"})
    with pytest.raises(ValueError, match=r"^dynamics\.tau, dynamics\.tau_spread"):
        sim.Simulation(cfg, seed=0)


@pytest.mark.parametrize("seed", ["abc", 1.7, True, -1, 2**63, np.float64(2.0)])
def test_simulation_seed_must_be_a_nonnegative_integer(seed):
    cfg = _load(mode="perfect")
    with pytest.raises(ValueError, match=r"^seed: must be an integer"):
        sim.Simulation(cfg, seed=seed)


def test_numpy_integer_seeds_are_accepted_everywhere():
    cfg = _load(mode="perfect", seed=np.int64(3))
    assert cfg.seed == 3 and type(cfg.seed) is int
    s = sim.Simulation(cfg, seed=np.uint32(4))
    assert s.seed == 4 and type(s.seed) is int
    assert sweep.parse_seeds([np.int64(2), 5]) == [2, 5]


@pytest.mark.parametrize("seeds", [2.0, True, [1.0], ["1"], None])
def test_sweep_seeds_must_be_a_count_a_string_or_integers(seeds):
    with pytest.raises(ValueError, match=r"^seeds: "):
        sweep.run_sweep(PRESET, {"duration": [0.3]}, seeds=seeds, progress=False)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ([("duration", 1.0)], r"^overrides: must be a mapping of dotted keys to values"),
        ({3: 1.0}, r"^overrides: keys must be .*str, got 3"),
    ],
)
def test_overrides_must_map_dotted_strings(overrides, match):
    with pytest.raises(ValueError, match=match):
        sim.load_config(PRESET, overrides)


def test_a_non_utf8_scenario_file_names_the_file(tmp_path):
    f = tmp_path / "latin1.toml"
    f.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ValueError, match=re.escape(str(f)) + ": not UTF-8"):
        sim.load_config(f)
    with pytest.raises(ValueError, match=re.escape(str(f)) + ": not UTF-8"):
        sim.SimConfig.from_toml(f)


def test_cli_out_that_is_a_file_is_a_clean_error(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    run = ["run", PRESET, "--set", "duration=0.3", "--set", "mode='perfect'", "--quiet"]
    assert cli.main([*run, "--out", str(f)]) == 2
    assert f"--out: {f} is a file" in capsys.readouterr().err
    grid = ["sweep", PRESET, "--grid", "duration=[0.3]", "--seeds", "0", "--backend", "serial"]
    assert cli.main([*grid, "--quiet", "--out", str(f / "table.csv")]) == 2
    assert f"--out: {f} is a file" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"^out: .* is a file"):
        sweep.run_sweep(PRESET, {"duration": [0.3]}, seeds=[0], progress=False, out=f / "t.csv")
    assert f.read_text() == "x"  # nothing was written


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (lambda c: setattr(c, "dt", float("nan")), "dt"),
        (lambda c: setattr(c.log, "every", 0), "log.every"),
        (lambda c: setattr(c.goal, "position", (0.0, 0.0)), "goal.position"),
        (lambda c: setattr(c.uvdar, "rate_hz", 1e9), "uvdar.rate_hz"),
        (lambda c: setattr(c, "control", {"foo": 1}), "control"),
    ],
)
def test_simulation_checks_a_config_changed_after_construction(change, key):
    cfg = copy.deepcopy(_load())
    change(cfg)
    with pytest.raises(ValueError, match=_key(key)):
        sim.Simulation(cfg, seed=0)


def test_python_dash_m_swarmfly_runs_the_cli():
    r = subprocess.run(
        [sys.executable, "-m", "swarmfly", "--help"], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and r.stdout.startswith("usage: swarmfly")


def test_a_seed_given_twice_is_refused_by_the_sweep_and_the_cli(capsys):
    # The same seed twice is the same run twice: it would count double in the means.
    with pytest.raises(ValueError, match=r"^seeds: seed 1 given twice"):
        sweep.run_sweep(PRESET, {"duration": [0.3]}, seeds=[1, 0, 1], progress=False)
    with pytest.raises(ValueError, match=r"^seeds: seed 1 given twice"):
        sweep.run_sweep(PRESET, {"duration": [0.3]}, seeds="0-2,1", progress=False)
    assert cli.main(["run", PRESET, "--seeds", "1,1", "--set", "duration=0.3", "--quiet"]) == 2
    assert "--seeds: seed 1 given twice" in capsys.readouterr().err


# ------------------------------------------------------------------- seeds up to 2**63 - 1
def test_seed_has_one_rule_up_to_2_63_minus_1_in_files_dicts_and_the_runner():
    # The seed never becomes a C++ int: the config loader takes the runner's range
    # (check_seed), not the int32 rule of the other integer keys, with the same message.
    for seed in (3_000_000_000, 2**63 - 1):
        assert _load(seed=seed).seed == seed
        assert sim.SimConfig.from_dict({"seed": seed}).seed == seed
    for bad in (2**63, -1):
        msgs = []
        for make in (
            lambda bad=bad: _load(seed=bad),
            lambda bad=bad: sim.SimConfig.from_dict({"seed": bad}),
            lambda bad=bad: sim.Simulation(_load(), seed=bad),
        ):
            with pytest.raises(ValueError, match=r"^seed: ") as info:
                make()
            msgs.append(str(info.value))
        assert len(set(msgs)) == 1 and "[0, 2**63 - 1]" in msgs[0], msgs


def test_a_run_with_a_seed_above_2_62_reruns_bit_for_bit_from_its_saved_config(tmp_path):
    seed = 2**62 + 1
    argv = ["run", PRESET, "--seeds", str(seed), "--set", "duration=1.0", "--quiet"]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 0
    stem = f"{PRESET}-seed{seed}"
    log = sim.SimLog.load(tmp_path / f"{stem}.npz")
    assert log.seed == seed and log.config.seed == seed and log.config.mode == "stack"
    rerun = tmp_path / "rerun"
    assert cli.main(["run", str(tmp_path / f"{stem}.toml"), "--out", str(rerun), "--quiet"]) == 0
    again = sim.SimLog.load(rerun / f"{stem}.npz")
    assert log.arrays.keys() == again.arrays.keys()
    for k in log.arrays:
        assert np.array_equal(log[k], again[k], equal_nan=True), k
    # and the seed is really used in full: 2**62 + 1 and 1 are different flights
    other = sim.Simulation(sim.load_config(tmp_path / f"{stem}.toml"), seed=1).run()
    assert not np.array_equal(log["p"], other["p"])


# ------------------------------------------------------------- name: a file-name stem
@pytest.mark.parametrize("name", ["", "a/b", "a\\b", "a\0b", ".", "..", "x" * 201, "/", 3])
def test_a_name_no_file_can_carry_is_refused_at_load_naming_name(name):
    with pytest.raises(ValueError, match=r"^name: "):
        _load(name=name)


def test_the_cli_refuses_a_name_with_a_slash_before_running(tmp_path, capsys):
    argv = ["run", PRESET, "--set", 'name="a/b"', "--set", "duration=0.3", "--quiet"]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 2
    assert "name: must not contain a path separator" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing ran, nothing was written


def test_the_longest_name_saves_and_reloads(tmp_path):
    cfg = _load(name="é" + "x" * 199, mode="perfect")
    log = sim.Simulation(cfg, seed=0).run()
    back = sim.SimLog.load(log.save(tmp_path)[0])
    assert back.config.name == cfg.name


def test_save_and_load_refuse_what_is_not_a_log_naming_it(tmp_path):
    import dataclasses

    log = sim.run("paper-static-goal", seed=0, overrides={"duration": 0.3})
    npz, toml = log.save(tmp_path)[:2]
    # a stem is a file name in out_dir ('../../escape' had written beside it, outside)
    for stem in ("../escape", "", 5):
        with pytest.raises(ValueError, match=r"^stem: "):
            log.save(tmp_path, stem=stem)
    assert not (tmp_path.parent / "escape.npz").exists()
    with pytest.raises(ValueError, match=r"^seed: must be an integer in \[0, "):
        dataclasses.replace(log, seed=-5).save(tmp_path)

    def bad(name: str, write) -> str:
        p = tmp_path / f"{name}.npz"
        write(p)
        (tmp_path / f"{name}.toml").write_text(toml.read_text())
        with pytest.raises(ValueError, match=r"^npz_path: ") as info:
            sim.SimLog.load(p)
        return str(info.value)

    data = npz.read_bytes()
    assert "cannot be read" in bad("truncated", lambda p: p.write_bytes(data[: len(data) // 2]))
    assert "cannot be read" in bad("text", lambda p: p.write_text("not a log"))

    def npy(p) -> None:
        with open(p, "wb") as f:
            np.save(f, np.zeros(3))

    assert "single array" in bad("npy", npy)
    assert "lacks the arrays" in bad("foreign", lambda p: np.savez(p, seed=np.int64(0), x=[1]))
    with np.load(npz) as f:
        arrays = dict(f)
    arrays["p"] = arrays["p"][:, :, :4]  # 4 agents where the configuration has 6
    assert "'p' has shape" in bad("shapes", lambda p: np.savez(p, **arrays))
    arrays["p"], arrays["seed"] = log["p"], np.array("abc")
    assert "no integer 'seed'" in bad("seed", lambda p: np.savez(p, **arrays))
    # the .toml beside the log (it had said "allow_pickle=False"), and a file as out_dir
    # (it had raised FileExistsError from mkdir)
    with pytest.raises(ValueError, match=r"^npz_path: .*: give the log's \.npz file"):
        sim.SimLog.load(toml)
    with pytest.raises(ValueError, match=r"^out_dir: .* is a file, not a directory"):
        log.save(npz)
    with pytest.raises(KeyError, match=r"'pos': no such array in the log; it has \[.*'p'"):
        log["pos"]
    back = sim.SimLog.load(npz)  # the log itself still loads, equal
    for k in log.arrays:
        np.testing.assert_array_equal(back[k], log[k])


# ------------------------------------------------------- log.every keeps the last period
def test_the_log_always_ends_with_the_last_period_whatever_log_every_is():
    # 53 periods of perfect sensing (logging does not feed back into the flight)
    cfg = _load(mode="perfect", duration=5.3)
    T = cfg.n_steps
    full = sim.Simulation(cfg, seed=2).run()
    assert full["t"].shape == (T,)
    for every in (7, 10, 52, 100_000):
        c = copy.deepcopy(cfg)
        c.log.every = every
        sub = sim.Simulation(c, seed=2).run()
        rows = sorted({*range(0, T, every), T - 1})
        assert sub["t"].shape == (C.n_logged(T, every),) == (len(rows),)
        assert sub["t"][-1] == full["t"][-1] == pytest.approx(cfg.duration)
        for k in ("t", "p", "v", "lam", "p_est"):
            assert np.array_equal(sub[k], full[k][:, rows] if full[k].ndim > 1 else full[k][rows])
        m, mf = sub.metrics(), full.metrics()
        # the *_final metrics are the end of the run's, not those of the last multiple of every
        assert m["goal_distance_final"] == pytest.approx(mf["goal_distance_final"], rel=1e-12)
        assert m["p_error_final"] == pytest.approx(mf["p_error_final"], rel=1e-12)
        # the subsampled polyline spans the same flight (shorter only by the cut corners)
        assert 0.9 * mf["trajectory_length"] < m["trajectory_length"] <= mf["trajectory_length"]


def test_trajectory_length_starts_at_the_start_positions() -> None:
    # The log begins after the first period: one period of 10 s had a length of 0.
    over = {"duration": 10.0, "dt": 10.0, "stack.velocity.max_gap": 10.0}  # Algorithm 1 runs
    log = sim.run("paper-static-goal", seed=0, overrides=over)
    a = log.arrays
    moved = np.linalg.norm(a["p"][:, 0] - a["start"], axis=-1).mean(axis=1)
    assert moved[0] > 0.5
    np.testing.assert_allclose(log.metrics()["trajectory_length"], moved, rtol=1e-12)


# ------------------------------------------------- metrics.v_desired follows the controller
@pytest.mark.parametrize(
    ("over", "want"),
    [
        ({}, 5.0),
        ({"stack.flocking.v_D": 3.0}, 3.0),
        ({"stack.flocking.v_D": 3.0, "metrics.v_desired": 2.5}, 2.5),
        ({"mode": "perfect", "control.v_D": 4.0}, 4.0),
        ({"mode": "perfect", "controller": "vasarhelyi"}, 6.0),
        ({"mode": "perfect", "controller": "vasarhelyi", "control.v_flock": 7.0}, 7.0),
    ],
)
def test_cvr_reference_speed_is_the_controllers_unless_set(over, want):
    cfg = _load(**over)
    assert cfg.cvr_v_desired == want
    assert sim.SimConfig.from_dict(tomllib.loads(cfg.to_toml())) == cfg
    log = sim.Simulation(cfg, seed=0).run()
    vc = log["v"].mean(axis=2)
    np.testing.assert_allclose(log.cvr_series(), np.hypot(vc[..., 0], vc[..., 1]) / want)


def test_cvr_of_a_slower_swarm_is_against_its_own_v_D():
    # The swarm told to fly at 3 m/s does so: its CVR is near 1, not 3/5 of it.
    over = {"stack.flocking.v_D": 3.0, "duration": 30.0}
    cvr = sim.run(PRESET, seed=0, overrides=over).metrics()["cvr_mean"][0]
    pinned = sim.run(PRESET, seed=0, overrides={**over, "metrics.v_desired": 5.0})
    assert cvr > 0.9
    assert pinned.metrics()["cvr_mean"][0] == pytest.approx(cvr * 3.0 / 5.0, rel=1e-12)


def test_a_zero_controller_speed_without_v_desired_names_metrics_v_desired():
    log = sim.Simulation(_load(**{"stack.flocking.v_D": 0.0}), seed=0).run()
    with pytest.raises(ValueError, match=r"^metrics\.v_desired: unset, .*stack\.flocking\.v_D"):
        log.metrics()


# ----------------------------------------- show prints the defaults of the table the mode reads
@pytest.mark.parametrize("preset", ["paper-static-goal", "paper-interception"])
@pytest.mark.parametrize("mode", ["stack", "perfect"])
def test_show_spells_out_the_read_table_and_loads_back_equal(preset, mode, capsys):
    from swarmfly import control
    from swarmfly.stack import StackParams

    assert cli.main(["show", preset, "--set", f'mode="{mode}"']) == 0
    shown = tomllib.loads(capsys.readouterr().out)
    cfg = sim.load_config(preset, {"mode": mode})
    assert sim.SimConfig.from_dict(shown) == cfg
    if mode == "stack":
        assert shown["control"] == {}
        want = StackParams()
        assert shown["stack"]["flocking"]["d_des"] == want.flocking.d_des
        assert shown["stack"]["bank"]["process_noise"] == list(want.bank.process_noise)
        assert shown["stack"]["fuse_vio"] is want.fuse_vio
        assert set(shown["stack"]) >= {"flocking", "mrse", "fusion", "velocity", "bank", "target"}
    else:
        assert shown["stack"] == {}
        assert shown["control"] == C.config_to_dict(control.FlockingParams())
    # the table the mode does not read stays empty: the shown file is a valid scenario
    other = "perfect" if mode == "stack" else "stack"
    with pytest.raises(ValueError, match=r"^(stack|control): only used when mode"):
        sim.SimConfig.from_dict({**shown, "mode": other})


@pytest.mark.parametrize("source", [3, None, 2.5, [PRESET]])
def test_a_scenario_that_is_no_name_path_or_dict_names_its_argument(source):
    # str(source) used to be looked up as a preset: "preset '3': unknown" (a KeyError)
    with pytest.raises(ValueError, match=r"^source: must be a preset name, a path .* or a dict"):
        sim.load_config(source)
    with pytest.raises(ValueError, match=r"^config: must be a preset name"):
        sim.run(source)
    with pytest.raises(ValueError, match=r"^scenario: must be a preset name"):
        sweep.run_sweep(source, seeds=[0], progress=False)
    with pytest.raises(ValueError, match=r"^data: must be a dict"):
        sim.apply_overrides(source, {"duration": 1.0})  # used to be a bare TypeError


@pytest.mark.parametrize("flag", ["no", 0, None])
def test_progress_and_validate_frames_must_be_bools(flag):
    # bool("no") is True: these flags used to take any object
    cfg = _load()
    with pytest.raises(ValueError, match=r"^validate_frames: must be a bool"):
        sim.Simulation(cfg, seed=0, validate_frames=flag)
    with pytest.raises(ValueError, match=r"^progress: must be a bool"):
        sim.Simulation(cfg, seed=0).run(progress=flag)
    with pytest.raises(ValueError, match=r"^progress: must be a bool"):
        sim.run(cfg, progress=flag)
    with pytest.raises(ValueError, match=r"^progress: must be a bool"):
        sweep.run_sweep(PRESET, {"duration": [0.3]}, seeds=[0], progress=flag)


@pytest.mark.parametrize("stack", [3, "stack", object()])
def test_a_stack_without_step_is_refused_at_construction(stack):
    # it used to fail inside run() with an AttributeError
    with pytest.raises(ValueError, match=r"^stack: must have a step\(frame\)"):
        sim.Simulation(_load(), seed=0, stack=stack)


def test_a_sweep_task_fn_must_be_callable():
    with pytest.raises(ValueError, match=r"^task_fn: must be callable"):
        sweep.run_sweep(PRESET, {"duration": [0.3]}, seeds=[0], progress=False, task_fn=3)


# --------------------------------------------------- valid-config fuzz: named at load
@pytest.mark.parametrize(
    ("over", "match"),
    [
        # a 3-marker row at the floored distance 0 had claimed R = 0 (the run aborted)
        ({"uvdar.min_range": 0.0}, r"^uvdar\.min_range: "),
        # the stack refuses counts above C_f: it had failed in the first period on vio_count
        ({"vio.max_features": 300}, r"^vio\.max_features: the VIO count reaches min"),
        (
            {"stack.fusion.max_features": 150.0},
            r"^vio\.max_features: .* <= stack\.fusion\.max_features",
        ),
        # the birth table would have taken ~16 GiB
        ({"vio.max_features": 2**31 - 1}, r"^vio\.max_features: "),
        # named as the stack's own field (velocity.self_id) only once the stack was built
        ({"stack.velocity.self_id": 2}, r"^stack\.velocity\.self_id: must not be an agent"),
        ({"target_sensor.sigma0": 1e-160}, r"^target_sensor\.sigma0: "),
        # a period over max_gap restarts eq:ve every period and nothing is ever fused: the
        # flights with and without Algorithm 1 had been the same bit for bit at dt = 0.6
        ({"dt": 0.6, "duration": 6.0}, r"^stack\.velocity\.max_gap: must be >= dt = 0\.6 s"),
        ({"stack.velocity.max_gap": 0.05}, r"^stack\.velocity\.max_gap: must be >= dt = 0\.1 s"),
        # the first period's assumed length is not the period: dt is
        (
            {"dt": 0.6, "duration": 6.0, "stack.nominal_period": 0.1},
            r"^stack\.velocity\.max_gap: must be >= dt",
        ),
    ],
)
def test_values_the_flight_would_refuse_are_named_at_load(over, match):
    with pytest.raises(ValueError, match=match):
        sim.load_config("paper-static-goal", over)


def test_a_long_period_is_fine_where_algorithm_1_does_not_run_or_max_gap_covers_it():
    for over in (
        {"dt": 0.6, "comm.enabled": True},
        {"dt": 0.6, "stack.velocity_estimator": False},
        {"dt": 0.6, "stack.velocity.max_gap": 0.6},
        {"dt": 0.5},  # max_gap 0.5 itself
        {"stack.nominal_period": 0.6},  # the first period's length only; dt = 0.1
    ):
        cfg = sim.load_config("paper-static-goal", {"duration": 6.0, **over})
        assert cfg.dt == over.get("dt", 0.1)


def test_a_vio_that_cannot_reach_c_f_may_allow_more_features():
    # The count never exceeds min(capacity, max_features): these grounds never reach 200.
    for over in ({"vio.capacity": 150.0}, {"vio.ground": "featureless"}):
        cfg = sim.load_config("paper-static-goal", {"vio.max_features": 300, **over})
        assert cfg.vio.max_features == 300


def test_a_subnormal_determinant_is_not_positive_definite_on_the_python_side():
    # as the core's check_covariance2: R = 1e-155 I had passed "> 0" and inverted to inf
    from swarmfly._validate import spd2_fault

    assert spd2_fault(np.array([np.eye(2), 1e-155 * np.eye(2)])) == (1, "positive definite")
    assert spd2_fault(np.array([1e-150 * np.eye(2)])) is None


def test_self_id_may_be_an_agent_index_when_algorithm_1_does_not_run():
    for over in ({"comm.enabled": True}, {"stack.velocity_estimator": False}):
        sim.load_config("paper-static-goal", {"stack.velocity.self_id": 2, **over})


@pytest.mark.parametrize(
    "over",
    [
        {"uvdar.radial_rel_2": 1e-12},
        {"uvdar.radial_rel_3": 1e-12},
        {"uvdar.lateral_abs_2": 1e-8},
        {"uvdar.radial_sigma_1": 1e-9},
    ],
)
def test_thin_or_near_sensors_fly(over):
    # Each had aborted with "obs_R[k]: must be positive definite" within a second.
    cfg = sim.load_config("paper-static-goal", {"duration": 2.0, **over})
    log = sim.Simulation(cfg, seed=0).run()
    assert np.isfinite(log["v_cmd"]).all()


def test_a_gate_turned_off_survives_the_saved_file(tmp_path):
    # TOML has no null: None had been left out and read back as the default 0.9999 gate, so
    # `swarmfly run` on the saved file flew another run (d_n 21.9 m against 13.4 m then;
    # 17.0 against 13.5 m on 2026-12-24).
    over = {"duration": 4.0, "uvdar.p_false": 0.3, "stack.bank.gate_probability": None}
    cfg = sim.load_config("paper-static-goal", {**over, "stack.mrse.gate_probability": None})
    log = sim.Simulation(cfg, seed=3).run()
    paths = log.save(tmp_path)
    assert "gate_probability = 1.0" in paths[1].read_text()
    again = sim.load_config(paths[1])
    assert again.stack["bank"]["gate_probability"] == 1.0
    assert again.stack["target"]["gate_probability"] == 0.9999  # not given: the default
    from swarmfly.stack import StackParams

    built = C.dataclass_from_dict(StackParams, again.stack, "stack")
    assert built.bank.gate_probability is None and built.mrse.gate_probability is None
    rerun = sim.Simulation(again, seed=3).run()
    for k, a in log.arrays.items():
        np.testing.assert_array_equal(rerun.arrays[k], a, err_msg=k)
    # the same gate without the file: off either way
    ones = {"stack.bank.gate_probability": 1.0, "stack.mrse.gate_probability": 1.0}
    cfg_1 = sim.load_config("paper-static-goal", {**over, **ones})
    np.testing.assert_array_equal(sim.Simulation(cfg_1, seed=3).run()["p"], log["p"])


def test_the_first_commands_keep_the_speed_limit():
    # The first period's acceleration limit had started from the (noisy, unlimited) VIO
    # velocity: commands of 4.8 m/s under v_max = 2 m/s, decaying by a_max dt a period.
    v_max = 2.0
    over = {"duration": 1.0, "vio.vel_noise": 3.0, "stack.flocking.v_max": v_max}
    cfg = sim.load_config("paper-static-goal", {**over, "stack.flocking.v_D": v_max})
    for seed in range(3):
        speed = np.linalg.norm(sim.Simulation(cfg, seed=seed).run()["v_cmd"], axis=-1)
        assert speed.max() <= v_max * (1 + 1e-12)
