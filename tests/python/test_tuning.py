"""Tests of the Q/R tuner (issue 7): consistency after tuning, identifiability of R,
NIS mode, the focal variant, robust loss per run, UVDAR data and bad input."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import swarmfly as sf

Q_TRUE = np.array([0.02, 0.05, 0.1, 0.2, 1.0, 0.5])
R_TRUE = np.array([0.25, 0.09])
P0 = np.ones(6)
# Tuning runs, and held-out runs (evaluation only, so many and long: the fraction of
# steps inside the band is itself a noisy, autocorrelated statistic).
N_TRAIN, N_STEPS, N_TEST, N_TEST_STEPS = 40, 150, 100, 300


@pytest.fixture(scope="module")
def gaussian() -> dict:
    rng = np.random.default_rng(7)
    train = sf.simulate_linear_runs(
        Q_TRUE, R_TRUE, n_runs=N_TRAIN, n_steps=N_STEPS, initial_covariance=P0, rng=rng
    )
    test = sf.simulate_linear_runs(
        Q_TRUE, R_TRUE, n_runs=N_TEST, n_steps=N_TEST_STEPS, initial_covariance=P0, rng=rng
    )
    return {"train": train, "test": test, "true": sf.NoiseParams(Q_TRUE, R_TRUE, P0)}


def _report(tag: str, res: sf.TuningResult, held: sf.ConsistencyStats) -> None:
    r = res.params.measurement_noise[0]
    print(
        f"\n{tag}: {res.summary.termination} in {res.summary.iterations} it, "
        f"{res.summary.time_s:.1f} s; R/R_true = {r / R_TRUE}; held-out NEES inside "
        f"{held.nees_fraction_inside:.3f} (mean {held.nees_mean:.3f}), NIS inside "
        f"{held.nis_fraction_inside:.3f} (mean {held.nis_mean:.3f}); training NEES inside "
        f"{res.before.nees_fraction_inside:.3f} -> {res.after.nees_fraction_inside:.3f}"
    )


def test_true_parameters_are_consistent(gaussian: dict) -> None:
    # The reference point of the other tests: with the true Q and R the held-out average
    # NEES stays in its 95 % band at about 95 % of the steps.
    s = sf.evaluate_consistency(*gaussian["test"], gaussian["true"])
    assert s.nees_fraction_inside >= 0.9
    assert abs(s.nees_mean - 6.0) < 0.2
    assert abs(s.nis_mean - 2.0) < 0.1


def test_a_gate_that_rejects_every_update_says_so(gaussian: dict) -> None:
    # A gate of probability 1e-12 rejects every correction (each NIS exceeds its tiny
    # chi-square bound): no NIS is left, so its statistics are NaN, and the call says why
    # instead of returning NaN unannounced. The NEES (against truth) is still evaluated.
    log, truth = gaussian["test"]
    with pytest.warns(RuntimeWarning, match="gate_probability=1e-12"):
        s = sf.evaluate_consistency(log, truth, gaussian["true"], gate_probability=1e-12)
    assert np.isnan(s.nis_mean) and np.isnan(s.nis_fraction_inside)
    assert np.all(s.nis_count == 0) and s.gated > 0
    assert np.isfinite(s.nees_mean)
    # A usual gate keeps most corrections: no warning (warnings are errors in this suite).
    s = sf.evaluate_consistency(log, truth, gaussian["true"], gate_probability=0.999)
    assert abs(s.nis_mean - 2.0) < 0.2


def test_a_tuning_whose_gate_rejects_every_update_says_so(gaussian: dict) -> None:
    # The tuners' before/after statistics come from the same filter run: the same NaN, and
    # the same warning (once), from the tuner the user called.
    log, truth = gaussian["train"]
    with pytest.warns(RuntimeWarning, match="tune_neighbour_filter: .*gate_probability=1e-12"):
        res = sf.tune_neighbour_filter(
            log, truth, gaussian["true"], gate_probability=1e-12, max_iterations=5
        )
    assert np.isnan(res.before.nis_mean) and np.isnan(res.after.nis_mean)
    assert res.before.gated > 0


@pytest.mark.parametrize("factor", [0.1, 10.0])
def test_nees_mode_recovers_R_and_is_consistent_on_held_out_runs(
    gaussian: dict, factor: float
) -> None:
    start = gaussian["true"].scaled(q=factor, r=factor)
    res = sf.tune_neighbour_filter(*gaussian["train"], start, mode="nees")
    held = sf.evaluate_consistency(*gaussian["test"], res.params)
    before = sf.evaluate_consistency(*gaussian["test"], start)
    _report(f"NEES mode from {factor}x", res, held)
    assert res.converged, res.summary.message
    assert before.nees_fraction_inside < 0.2  # the start is really wrong
    assert held.nees_fraction_inside >= 0.9
    np.testing.assert_allclose(res.params.measurement_noise[0], R_TRUE, rtol=0.2)
    # Unmeasured kinds (velocity, acceleration) are left alone.
    np.testing.assert_array_equal(res.params.measurement_noise[1:], start.measurement_noise[1:])
    assert res.after.nees_fraction_inside > res.before.nees_fraction_inside


def test_nis_mode_without_truth_gives_a_consistent_filter(gaussian: dict) -> None:
    # Innovations alone identify Q more weakly than errors against truth do: NIS mode gets
    # more (cheap) runs and more whiteness lags than the NEES tests.
    log, _ = sf.simulate_linear_runs(
        Q_TRUE, R_TRUE, n_runs=100, n_steps=250, initial_covariance=P0, rng=np.random.default_rng(7)
    )
    start = gaussian["true"].scaled(q=0.1, r=0.1)
    res = sf.tune_neighbour_filter(log, None, start, whiteness_lags=20)  # mode picked: nis
    held = sf.evaluate_consistency(*gaussian["test"], res.params)
    _report("NIS mode from 0.1x", res, held)
    assert res.mode == "nis"
    assert np.isnan(res.before.nees_mean)  # no truth, no NEES
    assert held.nees_fraction_inside >= 0.9
    assert held.nis_fraction_inside >= 0.9
    np.testing.assert_allclose(res.params.measurement_noise[0], R_TRUE, rtol=0.2)


def test_nees_alone_does_not_identify_R_the_added_terms_do(gaussian: dict) -> None:
    # With R held at twice the truth, Q can be bent until the NEES is consistent again:
    # a "consistent but suboptimal" filter. NEES matching alone cannot tell it from the
    # truth; the NIS and whiteness terms of the objective can (its cost is higher there).
    wrong_r = gaussian["true"].replace(measurement_noise=np.vstack([2 * R_TRUE, np.ones((2, 2))]))
    fix_r = np.zeros((3, 2), dtype=bool)
    nees_only = dict(mode="nees", nis_weight=0.0, whiteness_weight=0.0)
    bent = sf.tune_neighbour_filter(
        *gaussian["train"], wrong_r, tune_measurement_noise=fix_r, **nees_only
    )
    held = sf.evaluate_consistency(*gaussian["test"], bent.params)
    true_cost = sf.tune_neighbour_filter(*gaussian["train"], gaussian["true"], max_iterations=0)
    bent_cost = sf.tune_neighbour_filter(*gaussian["train"], bent.params, max_iterations=0)
    print(
        f"\nR = 2 R_true, Q re-tuned on NEES only: held-out NEES inside "
        f"{held.nees_fraction_inside:.3f}, NIS mean {held.nis_mean:.3f}; full objective "
        f"{bent_cost.summary.initial_cost:.3f} vs {true_cost.summary.initial_cost:.3f} at the truth"
    )
    assert held.nees_fraction_inside >= 0.6  # NEES alone is (nearly) satisfied ...
    assert (
        bent_cost.summary.initial_cost > 1.1 * true_cost.summary.initial_cost
    )  # ... the rest is not


def _focal_runs(
    n_runs: int,
    n_steps: int,
    tau: float,
    q: np.ndarray,
    r_pos: np.ndarray,
    r_acc: np.ndarray,
    seed: int,
    velocity_from_acceleration: bool = True,
):
    rng = np.random.default_rng(seed)
    dt = 0.1
    ed = np.exp(-dt / tau)
    x = np.zeros((n_runs, 6))
    x[:, 2:] = rng.standard_normal((n_runs, 4))
    truth = np.empty((n_runs, n_steps, 6))
    u = np.empty((n_runs, n_steps, 2))
    ud = rng.normal(0, 3, (n_runs, 2))
    for k in range(n_steps):
        if k % 30 == 0:
            ud = rng.normal(0, 3, (n_runs, 2))  # new desired velocity now and then
        u[:, k] = ud
        if k > 0:
            x[:, 0:2] += dt * x[:, 2:4] + 0.5 * dt * dt * x[:, 4:6]
            x[:, 2:4] = ed * x[:, 2:4] + (1 - ed) * ud
            if velocity_from_acceleration:  # the paper's A: the acceleration adds dt a
                x[:, 2:4] += dt * x[:, 4:6]
            x += rng.standard_normal((n_runs, 6)) * np.sqrt(q * dt)
        truth[:, k] = x
    kind = np.tile(np.where(np.arange(n_steps) % 2 == 0, 0, 2), n_runs)  # position, IMU, ...
    z = np.where(
        (kind == 0)[:, None],
        truth[:, :, 0:2].reshape(-1, 2)
        + rng.standard_normal((n_runs * n_steps, 2)) * np.sqrt(r_pos),
        truth[:, :, 4:6].reshape(-1, 2)
        + rng.standard_normal((n_runs * n_steps, 2)) * np.sqrt(r_acc),
    )
    log = sf.TuningLog(
        t=np.tile(np.arange(n_steps) * dt, n_runs),
        run=np.repeat(np.arange(n_runs), n_steps),
        kind=kind,
        z=z,
        u=u.reshape(-1, 2),
        x0=np.zeros((n_runs, 6)),
    )
    return log, truth.reshape(-1, 6)


def test_focal_variant_recovers_position_and_imu_noise() -> None:
    tau = 0.6
    q = np.array([0.01, 0.01, 0.05, 0.05, 0.5, 0.5])
    r_pos, r_acc = np.array([0.5, 0.3]), np.array([0.04, 0.09])
    log, truth = _focal_runs(30, 150, tau, q, r_pos, r_acc, seed=3)
    p0 = np.array([1e-6, 1e-6, 1.0, 1.0, 1.0, 1.0])
    start = sf.NoiseParams(q * 10, np.vstack([r_pos, np.ones(2), r_acc]) * 10, p0)
    res = sf.tune_focal_filter(log, truth, start, tau=tau)
    r = res.params.measurement_noise
    print(f"\nfocal: R_pos/true {r[0] / r_pos}, R_acc/true {r[2] / r_acc}, {res!r}")
    assert res.converged
    # 30 runs with 75 position and 75 IMU updates each: R to 30 % (the neighbour tests,
    # with more updates per parameter, hold 20 %).
    np.testing.assert_allclose(r[0], r_pos, rtol=0.3)
    np.testing.assert_allclose(r[2], r_acc, rtol=0.3)
    assert res.after.nees_fraction_inside >= 0.85
    assert res.before.nees_fraction_inside < 0.2


def test_focal_tuner_takes_the_a_the_stack_flies() -> None:
    # Runs of the consistent focal model (EnhancedMrseParams.velocity_from_acceleration=False, the
    # stack's recommended setting): the tuner and the evaluation must run that A, or Q
    # absorbs the model error.
    tau = 0.6
    q = np.array([0.01, 0.01, 0.05, 0.05, 0.5, 0.5])
    r_pos, r_acc = np.array([0.5, 0.3]), np.array([0.04, 0.09])
    log, truth = _focal_runs(
        30, 150, tau, q, r_pos, r_acc, seed=3, velocity_from_acceleration=False
    )
    p0 = np.array([1e-6, 1e-6, 1.0, 1.0, 1.0, 1.0])
    true = sf.NoiseParams(q, np.vstack([r_pos, np.ones(2), r_acc]), p0)
    kw = {"model": "focal", "tau": tau}
    right = sf.evaluate_consistency(log, truth, true, **kw, velocity_from_acceleration=False)
    wrong = sf.evaluate_consistency(log, truth, true, **kw)  # the paper's A, the default
    print(
        f"\nNEES mean with the true Q/R: right A {right.nees_mean:.2f}, paper's A {wrong.nees_mean:.1f}"
    )
    assert 5.0 < right.nees_mean < 7.0
    assert wrong.nees_mean > 20.0
    start = sf.NoiseParams(q * 10, np.vstack([r_pos, np.ones(2), r_acc]) * 10, p0)
    res = sf.tune_focal_filter(log, truth, start, tau=tau, velocity_from_acceleration=False)
    bent = sf.tune_focal_filter(log, truth, start, tau=tau)
    qv, qv_bent = res.params.process_noise[2:4] / q[2:4], bent.params.process_noise[2:4] / q[2:4]
    print(f"velocity Q / true: right A {qv}, paper's A {qv_bent}")
    assert res.converged
    assert res.after.nees_fraction_inside >= 0.85
    assert np.all((qv > 0.5) & (qv < 2.0))
    assert np.all(qv_bent > 10.0)  # the double-counted dt a, taken for velocity noise
    with pytest.raises(ValueError, match="velocity_from_acceleration"):
        sf.tune_focal_filter(log, truth, start, tau=tau, velocity_from_acceleration="False")
    with pytest.raises(ValueError, match="velocity_from_acceleration"):
        sf.evaluate_consistency(log, truth, true, **kw, velocity_from_acceleration=0)


def test_robust_loss_acts_per_run(gaussian: dict) -> None:
    # Two runs whose measurements carry 30x the noise: without a robust loss they pull R
    # up; a Cauchy loss on the run blocks discounts them.
    log, truth = gaussian["train"]
    z = log.z.copy()
    rng = np.random.default_rng(1)
    bad = np.flatnonzero(np.isin(log.run, [3, 17]))
    z[bad] = truth[bad, :2] + rng.standard_normal((bad.size, 2)) * np.sqrt(30 * R_TRUE)
    dirty = sf.TuningLog(t=log.t, run=log.run, kind=log.kind, z=z, R=log.R)
    plain = sf.tune_neighbour_filter(dirty, truth, gaussian["true"])
    robust = sf.tune_neighbour_filter(dirty, truth, gaussian["true"], loss="cauchy", loss_scale=1.0)
    e_plain = np.abs(np.log(plain.params.measurement_noise[0] / R_TRUE)).max()
    e_robust = np.abs(np.log(robust.params.measurement_noise[0] / R_TRUE)).max()
    print(f"\ncontaminated runs: max |log R/R_true| {e_plain:.3f} plain, {e_robust:.3f} Cauchy")
    assert e_robust < 0.5 * e_plain
    assert e_robust < np.log(1.2)


def _script():
    path = Path(__file__).resolve().parents[2] / "experiments" / "tune_filters.py"
    spec = importlib.util.spec_from_file_location("tune_filters", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["tune_filters"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_uvdar_data_tuning_beats_the_defaults(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The script in --quick mode: the simulation's non-Gaussian, distance-dependent UVDAR
    # model; the tuner must improve the fraction of held-out steps inside the band over
    # the defaults (the bank's Q with the R the sensor claims). (The mean NEES itself is
    # dominated by a few heavy-tailed events on such data and is only printed.)
    mod = _script()
    out = mod.run(quick=True, out=tmp_path)
    printed = capsys.readouterr().out
    with capsys.disabled():
        print("\n" + printed)
    assert "UVDAR model: swarmfly.sim.sensors.Uvdar" in printed
    assert out["plot"].is_file() and out["plot"].stat().st_size > 1000
    assert f"plot: {out['plot']}" in printed
    st = out["stats"]
    tuned, defaults = st["tuned, NEES mode"], st["defaults (claimed R)"]
    assert tuned.nees_fraction_inside > defaults.nees_fraction_inside
    # at_bounds lists exactly the moved entries at exp(-25) or exp(15) (recomputed here from
    # the values); NIS mode on this data leaves some there, and the script prints them.
    res = out["nis_result"]
    names = ["q_x", "q_y", "q_vx", "q_vy", "q_ax", "q_ay"]
    names += [f"r_{k}_{a}" for k in ("pos", "vel", "acc") for a in "xy"]
    v0 = np.concatenate(
        [res.initial_params.process_noise, res.initial_params.measurement_noise.ravel()]
    )
    v1 = np.concatenate([res.params.process_noise, res.params.measurement_noise.ravel()])
    on = (v1 != v0) & (
        np.isclose(v1, np.exp(-25.0), rtol=1e-5) | np.isclose(v1, np.exp(15.0), rtol=1e-5)
    )
    assert res.at_bounds == tuple(n for n, b in zip(names, on) if b)
    assert res.at_bounds
    assert f"at a bound of the search: {', '.join(res.at_bounds)}" in printed
    for n in res.at_bounds:
        assert any(
            line.startswith(n) and "(at a bound" in line for line in res.table().splitlines()
        )
    with pytest.raises(SystemExit) as exc:  # the command line parses
        mod.main(["--help"])
    assert exc.value.code == 0


def test_chi2_interval_matches_scipy() -> None:
    lo, hi = sf.chi2_interval(0.95, 6, 50)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 300) / 50, rel=1e-10)
    assert hi == pytest.approx(stats.chi2.ppf(0.975, 300) / 50, rel=1e-10)


@pytest.mark.parametrize(
    "p, dof, n", [(0.95, 6, 2**31 - 1), (0.95, 1e4, 10**8), (0.99, 2, 5 * 10**6), (0.95, 6, 10**6)]
)
def test_chi2_interval_of_a_mean_over_very_many_samples_matches_scipy(p, dof, n) -> None:
    # The series behind the quantile stopped after 1e5 terms and lost its exponent to
    # cancellation: at n = 2**31 - 1 the lower half-width was 0.6 % off, at dof 1e4 and
    # n = 1e8 38 %. The half-widths (the interval's width about dof) now agree to 1e-8.
    lo, hi = sf.chi2_interval(p, dof, n)
    want = stats.chi2.ppf([(1 - p) / 2, (1 + p) / 2], dof * n) / n
    assert (lo - dof) / (want[0] - dof) == pytest.approx(1.0, abs=1e-8)
    assert (hi - dof) / (want[1] - dof) == pytest.approx(1.0, abs=1e-8)


def test_bad_input_raises(gaussian: dict) -> None:
    log, truth = gaussian["train"]
    p = gaussian["true"]
    with pytest.raises(ValueError, match="no runs"):
        sf.tune_neighbour_filter([], None, p)
    with pytest.raises(ValueError, match="mismatched lengths"):
        sf.tune_neighbour_filter(log, truth[:-1], p)
    with pytest.raises(ValueError, match="truth"):
        sf.tune_neighbour_filter(log, None, p, mode="nees")
    bad_t = truth.copy()
    bad_t[5, 2] = np.nan
    with pytest.raises(ValueError, match="truth"):
        sf.tune_neighbour_filter(log, bad_t, p)
    z = log.z.copy()
    z[3] = np.nan
    with pytest.raises(ValueError, match="z: row 3"):
        sf.tune_neighbour_filter({"t": log.t, "run": log.run, "kind": log.kind, "z": z}, truth, p)
    R = log.R.copy()
    R[4, 0, 0] = np.inf  # named by row, as z's (had been "R: must be finite" for the log)
    with pytest.raises(ValueError, match=r"^R: row 4 is a measurement but R is"):
        sf.TuningLog(t=log.t, run=log.run, kind=log.kind, z=log.z, R=R)
    with pytest.raises(KeyError, match="no_such_option"):
        sf.tune_neighbour_filter(log, truth, p, no_such_option=1)
    with pytest.raises(ValueError, match="burn_in"):
        sf.tune_neighbour_filter(log, truth, p, burn_in=-1)
    with pytest.raises(ValueError, match="burn_in"):
        sf.tune_neighbour_filter(log, truth, p, burn_in=10_000)
    with pytest.raises(ValueError, match="process_noise"):
        sf.NoiseParams(process_noise=[1, 1, 1, 1, 1, -1])
    kind = log.kind.copy()
    kind[0] = -1  # a run must start with a position (or have x0)
    with pytest.raises(ValueError, match="kind"):
        sf.tune_neighbour_filter(sf.TuningLog(t=log.t, run=log.run, kind=kind, z=log.z), truth, p)
    with pytest.raises(ValueError, match="kind"):  # acceleration rows: focal model only
        k2 = log.kind.copy()
        k2[5] = 2
        sf.tune_neighbour_filter(sf.TuningLog(t=log.t, run=log.run, kind=k2, z=log.z), truth, p)
    with pytest.raises(ValueError, match="u"):  # the focal model needs its input
        sf.tune_focal_filter(log, truth, p, tau=0.5)
    with pytest.raises(ValueError, match="nothing to tune"):
        sf.tune_neighbour_filter(
            log, truth, p, tune_process_noise=False, tune_measurement_noise=False
        )
    run = log.run.copy()
    run[:5] = 99  # run 0's first rows relabelled after run 99 exists? make it non-contiguous
    run[-5:] = 99
    with pytest.raises(ValueError, match="contiguous"):
        sf.TuningLog(t=log.t, run=run, kind=log.kind, z=log.z)


def test_options_the_data_cannot_serve_name_the_option(gaussian: dict) -> None:
    """NIS terms asked for but impossible had been dropped silently: NIS mode then fitted the
    scale-free whiteness terms alone and collapsed R (to 1e-8 of the truth, held-out NEES
    3e8), reported as converged; with no other group the error had blamed the burn-in."""
    log, truth = gaussian["train"]  # 150 steps, burn-in 10: 140 position updates per axis
    p = gaussian["true"]
    for kw in ({"nis_window": 141}, {"nis_window": 10**6}):
        with pytest.raises(ValueError, match=r"^nis_window: no stream has nis_window = \d+ "):
            sf.tune_neighbour_filter(log, None, p, mode="nis", **kw)
        with pytest.raises(ValueError, match=r"^nis_window: .*has 140\).*or set nis_weight = 0"):
            sf.tune_neighbour_filter(log, truth, p, **kw)
    # 140 updates serve a window of 140 (one term): no error
    sf.tune_neighbour_filter(log, None, p, mode="nis", nis_window=140, max_iterations=1)
    with pytest.raises(ValueError, match=r"^nis_weight: NIS mode needs nis_weight > 0"):
        sf.TuningOptions(mode="nis", nis_weight=0.0)
    with pytest.raises(ValueError, match=r"^nis_weight: NIS mode needs nis_weight > 0"):
        sf.tune_neighbour_filter(log, None, p, nis_weight=0.0)  # mode picked: no truth
    # NEES mode without its NIS term stays fine (the NEES anchors the scale)
    sf.tune_neighbour_filter(log, truth, p, nis_weight=0.0, max_iterations=1)
    # Short runs: 3 updates after the burn-in, the default window of 4 names nis_window
    short, _ = sf.simulate_linear_runs(
        Q_TRUE, R_TRUE, n_runs=20, n_steps=13, rng=np.random.default_rng(1)
    )
    with pytest.raises(ValueError, match=r"^nis_window: .*has 3\)"):
        sf.tune_neighbour_filter(short, None, p)


def test_probability_and_shapes_are_named_as_the_rule_says() -> None:
    # 1 - 1e-16 had passed the options and then failed in the core as "p: ..., got 1"
    with pytest.raises(ValueError, match=r"^probability: must lie in \(0, 1\), at most"):
        sf.TuningOptions(probability=0.9999999999999999)
    core = sf.TuningOptions().to_core("nees")
    core.probability = 0.9999999999999999
    with pytest.raises(ValueError, match=r"^probability: must lie in \(0, 1\), at most 1 - 1e-15"):
        core.validate()
    sf.TuningOptions(probability=1 - 1e-15)  # the bound itself is fine
    # a 2x2 covariance where the variances belong: the shape, not "entries must be > 0"
    with pytest.raises(ValueError, match=r"^measurement_noise: must have shape \(3, 2\) or"):
        sf.NoiseParams(measurement_noise=np.eye(2))
    with pytest.raises(ValueError, match=r"^measurement_noise: entries must be > 0"):
        sf.NoiseParams(measurement_noise=[0.0, 1.0])


def test_non_converged_solve_says_so(gaussian: dict) -> None:
    res = sf.tune_neighbour_filter(
        *gaussian["train"], gaussian["true"].scaled(0.1, 0.1), max_iterations=1
    )
    assert not res.converged
    assert res.summary.termination == "NO_CONVERGENCE"
    assert "converged=False" in repr(res)


def test_simulated_run_counts_are_checked_before_allocating(monkeypatch) -> None:
    """n_runs * n_steps rows are allocated at once: sizes beyond int or beyond memory raise
    a ValueError naming the argument instead of a MemoryError (or the OOM killer)."""
    from swarmfly import _validate

    args = dict(
        process_noise=np.ones(6), measurement_noise=np.ones(2), rng=np.random.default_rng(0)
    )
    with pytest.raises(ValueError, match=r"^n_steps: must be an integer in \[1, 2147483647\]"):
        sf.simulate_linear_runs(**args, n_runs=1, n_steps=2**40)
    monkeypatch.setattr(_validate, "_physical_memory", lambda: 2**20)  # pretend 1 MiB
    with pytest.raises(ValueError, match=r"^n_steps: 10 x 10000 simulated rows would take"):
        sf.simulate_linear_runs(**args, n_runs=10, n_steps=10**4)
    log, truth = sf.simulate_linear_runs(**args, n_runs=2, n_steps=5)
    assert len(log) == 10
    assert truth.shape == (10, 6)
    # Stamps and variances past the filters' bounds name the argument (dt = 1e300 had been
    # blamed on the data: "z: row 1 is a measurement but z is [inf, inf]").
    with pytest.raises(ValueError, match=r"^dt: the last stamp"):
        sf.simulate_linear_runs(**args, n_runs=1, n_steps=3, dt=1e300)
    with pytest.raises(ValueError, match=r"^process_noise: entries must be at most 1e30"):
        sf.simulate_linear_runs(**(args | {"process_noise": np.full(6, 1e31)}), n_runs=1, n_steps=3)


def test_to_filter_params_base_must_be_neighbour_filter_params() -> None:
    # a wrong base used to end in an AttributeError ('int' object has no attribute 'replace')
    with pytest.raises(ValueError, match=r"^base: must be a NeighbourFilterParams, got int"):
        sf.NoiseParams().to_filter_params(base=3)
    base = sf.NeighbourFilterParams(timeout=1.5)
    out = sf.NoiseParams(process_noise=np.full(6, 0.3)).to_filter_params(base=base)
    assert out.timeout == 1.5 and np.all(out.process_noise == 0.3)


def test_consistency_stats_repr_is_a_summary_not_the_arrays():
    # The repr had printed every per-step array: thousands of lines for a long log.
    n = 5000
    z = np.zeros(n)
    stats = sf.tuning.ConsistencyStats(
        nees=z, nees_count=z.astype(np.int64), nees_lo=z, nees_hi=z, nis=z,
        nis_count=z.astype(np.int64), nis_lo=z, nis_hi=z, nees_fraction_inside=0.95,
        nis_fraction_inside=0.9, nees_mean=6.1, nis_mean=2.05, gated=3, recreated=0,
    )  # fmt: skip
    text = repr(stats)
    assert len(text) < 300 and "\n" not in text
    assert "steps=5000" in text and "nees_mean=6.1" in text and "gated=3" in text
