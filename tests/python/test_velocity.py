"""Tests of the first-order fit of eq:ve and of Algorithm 1 (VelocityEstimator)."""

from __future__ import annotations

import numpy as np
import pytest

import swarmfly


def simulate_first_order(
    q1: float, q2: float, sigma: float, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """eq:ve with equation noise N(0, sigma^2) per axis and a piecewise-constant input."""
    v_d = np.repeat(rng.uniform(-5, 5, size=(n // 10 + 1, 2)), 10, axis=0)[:n]
    v_e = np.zeros((n, 2))
    w = rng.normal(0.0, sigma, size=(n, 2))
    for k in range(1, n):
        v_e[k] = q1 * v_e[k - 1] + q2 * v_d[k] + w[k]
    return v_e, v_d


def design(v_e: list[np.ndarray], v_d: list[np.ndarray]) -> np.ndarray:
    """The stacked regressor [v_e(k), v_d(k+1)] of the system after eq:ve (both axes)."""
    rows = [np.stack([e[:-1].ravel(), d[1:].ravel()], axis=1) for e, d in zip(v_e, v_d)]
    return np.concatenate(rows)


# ---------------------------------------------------------------- fit_first_order


def test_fit_recovers_known_parameters_within_noise_derived_tolerance() -> None:
    rng = np.random.default_rng(1)
    q1, q2, sigma = 0.85, 0.15, 0.04
    series = [simulate_first_order(q1, q2, sigma, 150, rng) for _ in range(4)]
    v_e = [s[0] for s in series]
    v_d = [s[1] for s in series]
    fit = swarmfly.fit_first_order(v_e, v_d)
    # Tolerance from the noise: OLS covariance sigma^2 (X^T X)^-1 with the TRUE sigma
    # (not the fit's own estimate); 4.5 standard deviations fail with probability < 1e-5.
    X = design(v_e, v_d)
    sd = sigma * np.sqrt(np.diag(np.linalg.inv(X.T @ X)))
    assert abs(fit.q1 - q1) < 4.5 * sd[0]
    assert abs(fit.q2 - q2) < 4.5 * sd[1]
    # The fit's own standard errors estimate those (residual sigma within 10 %, n = 1192).
    assert fit.q1_std == pytest.approx(sd[0], rel=0.1)
    assert fit.q2_std == pytest.approx(sd[1], rel=0.1)
    assert fit.residual_sigma == pytest.approx(sigma, rel=0.1)
    assert fit.n_equations == 4 * 2 * 149
    assert fit.n_series == 4
    # Ceres == closed form, and the closed form == NumPy's lstsq.
    assert fit.q1 == pytest.approx(fit.q1_closed_form, abs=1e-6)
    assert fit.q2 == pytest.approx(fit.q2_closed_form, abs=1e-6)
    y = np.concatenate([e[1:].ravel() for e in v_e])
    q_np = np.linalg.lstsq(X, y, rcond=None)[0]
    assert fit.q1_closed_form == pytest.approx(q_np[0], abs=1e-9)
    assert fit.q2_closed_form == pytest.approx(q_np[1], abs=1e-9)
    np.testing.assert_allclose(fit.residuals, y - X @ [fit.q1, fit.q2], atol=1e-9)
    assert fit.residual_rms == pytest.approx(np.sqrt(np.mean(fit.residuals**2)))
    assert fit.dc_gain == pytest.approx(fit.q2 / (1 - fit.q1))
    # The same series as a (k, n, 2) stack give the same fit.
    stacked = swarmfly.fit_first_order(np.stack(v_e), np.stack(v_d))
    assert stacked.q1 == pytest.approx(fit.q1, abs=1e-12)
    assert stacked.n_series == 4


def test_fit_standard_errors_are_calibrated_over_seeds() -> None:
    # Across 200 independent data sets the z-score (q_hat - q) / q_std is ~N(0, 1): the
    # fraction inside +-1.96 is 0.95 (binomial sd 0.015; the band is > 3 sd wide).
    rng = np.random.default_rng(7)
    q1, q2, sigma = 0.7, 0.3, 0.1
    z = []
    for _ in range(200):
        v_e, v_d = simulate_first_order(q1, q2, sigma, 80, rng)
        fit = swarmfly.fit_first_order(v_e, v_d)
        z.append([(fit.q1 - q1) / fit.q1_std, (fit.q2 - q2) / fit.q2_std])
    inside = np.mean(np.abs(np.asarray(z)) < 1.96, axis=0)
    assert np.all((inside > 0.90) & (inside < 0.99)), inside


def test_fit_noiseless_is_exact_and_ceres_matches_closed_form() -> None:
    rng = np.random.default_rng(3)
    v_e, v_d = simulate_first_order(0.6, 0.38, 0.0, 50, rng)
    fit = swarmfly.fit_first_order(v_e, v_d)
    assert fit.q1 == pytest.approx(0.6, abs=1e-9)
    assert fit.q2 == pytest.approx(0.38, abs=1e-9)
    assert fit.residual_max_abs < 1e-9
    assert fit.r_squared == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("scale", [1e-300, 1e-170, 1e-12, 1e-10, 1e-8, 1e80, 1e140])
def test_fit_does_not_depend_on_the_units_of_the_velocities(scale: float) -> None:
    """eq:ve is homogeneous: the same series in other units give the same q1, q2 and
    standard errors, and residuals in those units. The fit had stopped at q1 = 0.088 for
    velocities of 1e-10 m/s and at q1 = q2 = 0 below 1e-12 (an absolute gradient tolerance),
    and had overflowed at 1e155, each reported as converged. Beyond 1e150, the core's bound
    on every velocity, a sample is refused naming its series (1e300 in v_d had been
    refused as "v_e: all-zero regressor")."""
    rng = np.random.default_rng(0)
    v_e, v_d = simulate_first_order(0.8, 0.2, 0.01, 300, rng)
    ref = swarmfly.fit_first_order(v_e, v_d)
    assert ref.q1 == pytest.approx(ref.q1_closed_form, rel=1e-9)
    fit = swarmfly.fit_first_order(v_e * scale, v_d * scale)
    for name in ("q1", "q2", "q1_closed_form", "q2_closed_form", "q1_std", "q2_std"):
        assert getattr(fit, name) == pytest.approx(getattr(ref, name), rel=1e-9), name
    assert fit.r_squared == pytest.approx(ref.r_squared, rel=1e-12)
    for name in ("residual_rms", "residual_sigma", "residual_max_abs", "residual_rms_x"):
        assert getattr(fit, name) / scale == pytest.approx(getattr(ref, name), rel=1e-6), name
    np.testing.assert_allclose(np.asarray(fit.residuals) / scale, ref.residuals, atol=1e-6)
    big = v_d.copy()
    big[3, 1] = 1e300
    with pytest.raises(
        ValueError, match=r"^v_d\[0\]: must be finite and at most 1e150.*sample 3 axis 1"
    ):
        swarmfly.fit_first_order(v_e, big)


@pytest.mark.parametrize(
    ("v_e", "v_d", "match"),
    [
        (np.zeros((1, 2)), np.zeros((1, 2)), r"v_e\[0\]: too short"),
        (np.array([[0.0, 1.0], [2.0, 3.0]]), np.ones((2, 2)), "too short"),
        (np.zeros((10, 2)), np.zeros((9, 2)), r"v_d\[0\]: must have as many samples"),
        (np.zeros((10, 3)), np.zeros((10, 3)), r"v_e: must have shape \(n, 2\)"),
        (np.full((10, 2), np.nan), np.ones((10, 2)), "v_e: must be finite"),
        (np.arange(20.0).reshape(10, 2), np.full((10, 2), 3.0), "constant input"),
        # v_e(k) = 0.5 v_d(k+1) on every row: the two regressors are proportional
        (0.5 * (np.arange(20.0).reshape(10, 2) + 2), np.arange(20.0).reshape(10, 2), "rank"),
        ([], [], "non-empty"),
        ("abc", "abc", "v_e"),
    ],
)
def test_fit_bad_input_raises(v_e: object, v_d: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        swarmfly.fit_first_order(v_e, v_d)  # type: ignore[arg-type]


def test_fit_bad_series_lists_and_options_raise() -> None:
    rng = np.random.default_rng(0)
    v_e, v_d = simulate_first_order(0.8, 0.2, 0.01, 30, rng)
    with pytest.raises(ValueError, match="as many series"):
        swarmfly.fit_first_order([v_e, v_e], [v_d])
    bad = v_d.copy()
    bad[4, 1] = np.inf
    with pytest.raises(ValueError, match=r"v_d\[1\]: must be finite"):
        swarmfly.fit_first_order([v_e, v_e], [v_d, bad])
    with pytest.raises(ValueError, match="min_equations"):
        swarmfly.fit_first_order(v_e, v_d, min_equations=2)
    with pytest.raises(ValueError, match="min_reciprocal_condition"):
        swarmfly.fit_first_order(v_e, v_d, min_reciprocal_condition=-1.0)


# ---------------------------------------------------------------- Algorithm 1


def lattice(n: int, d: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """A jittered triangular lattice of n UAVs (world frame)."""
    cols = int(np.ceil(np.sqrt(n)))
    k = np.arange(n)
    r, c = k // cols, k % cols
    x = np.stack([d * (c + 0.5 * (r % 2)), d * 0.866 * r], axis=1)
    return x + rng.normal(0.0, jitter, size=(n, 2))


def true_commands(
    fp: swarmfly.FlockingParams,
    x: np.ndarray,
    v: np.ndarray,
    goal: np.ndarray,
    is_target: bool = False,
) -> swarmfly.ControlOutput:
    """Every UAV's own eq:control output from the exact relative states of all others."""
    n = x.shape[0]
    ii, jj = np.nonzero(~np.eye(n, dtype=bool))
    return swarmfly.FlockingController(fp).command(
        ii,
        x[jj] - x[ii],
        v[jj] - v[ii],
        goal_rel=goal[None, :] - x,
        goal_is_target=is_target,
        obs_id=jj,
    )


def command_of(
    fp: swarmfly.FlockingParams, p: np.ndarray, v: np.ndarray, goal_rel: np.ndarray
) -> swarmfly.ControlOutput:
    """One UAV's eq:control output for relative neighbours p, v (exact)."""
    m = p.shape[0]
    return swarmfly.FlockingController(fp).command(
        np.zeros(m, dtype=np.int64), p, v, goal_rel=goal_rel[None, :]
    )


def test_fully_observable_exact_states_reproduce_commanded_velocity() -> None:
    # The homogeneity assumption made exact: f sees every UAV i sees, states exact. Also
    # with a moving target close to the swarm (it joins N inside d_min).
    rng = np.random.default_rng(11)
    params = swarmfly.VelocityEstimatorParams(focal_rule="candidate", self_id=99)
    worst, target_joined = 0.0, 0
    for trial in range(20):
        x = lattice(7, 11.0, 2.0, rng)
        v = rng.normal([4.0, 1.0], 1.0, size=(7, 2))
        is_target = trial % 2 == 1
        goal = x[5] + [6.0, 3.0] if is_target else np.array([500.0, -200.0])
        out = true_commands(params.flocking, x, v, goal, is_target)
        target_joined += int(out.target_in_n.sum())
        f = 3
        others = np.array([j for j in range(7) if j != f])
        for i, uid in enumerate(others):
            vd, _, _ = swarmfly.estimate_desired_velocity(
                params,
                others,
                x[others] - x[f],
                v[others] - v[f],
                np.zeros((6, 2, 2)),
                i,
                v[f],
                goal - x[f],
                is_target,
            )
            worst = max(worst, float(np.linalg.norm(vd - out.v_d[uid])))
    print(f"\nfully observable, exact states: max |v_d^i estimate - command| = {worst:.2e} m/s")
    assert worst < 1e-9
    assert target_joined > 0  # the target branch of eq:vg was exercised


def test_partially_observable_neighbourhood_error_grows_but_stays_bounded() -> None:
    # f hides h of i's true neighbours (other than f itself) from its surroundings model.
    # Before the speed limit v_d = kp r_d + kv r_d_dot + v_G (eq:control), and the speed
    # limit is a projection onto a disc (1-Lipschitz), so the error of v_d^i obeys
    #   |dv_d| <= kp |d r_d| + kv |d r_d_dot| + |d v_G|  and  |dv_d| <= 2 v_max,
    # where d is estimate minus truth of the controller's own intermediate outputs. The
    # controller's emergency separation push (outside eq:control, not reported) is switched
    # off here so that the bound is checked exactly.
    rng = np.random.default_rng(5)
    params = swarmfly.VelocityEstimatorParams(
        flocking=swarmfly.FlockingParams(safety_distance=0.0), focal_rule="candidate", self_id=99
    )
    fp = params.flocking
    errs: dict[int, list[float]] = {0: [], 1: [], 2: [], 3: []}
    for _ in range(60):
        n = 12
        x = lattice(n, 12.0, 2.5, rng)
        v = rng.normal([4.0, 0.0], 0.7, size=(n, 2))
        goal = np.array([800.0, 300.0])
        f = int(np.argmin(np.linalg.norm(x - x.mean(axis=0), axis=1)))
        out = true_commands(fp, x, v, goal)
        sel = out.selected.reshape(n, n - 1)
        for i in range(n):
            if i == f or np.linalg.norm(x[i] - x[f]) > fp.perception_radius:
                continue
            others_i = np.array([j for j in range(n) if j != i])
            true_nb = [int(j) for j in others_i[sel[i]] if j != f]
            for h in errs:
                if h > len(true_nb):
                    continue
                hidden = set(rng.choice(true_nb, size=h, replace=False).tolist())
                seen = np.array([j for j in range(n) if j != f and j not in hidden])
                ii = int(np.nonzero(seen == i)[0][0])
                vd, nb_ids, _ = swarmfly.estimate_desired_velocity(
                    params,
                    seen,
                    x[seen] - x[f],
                    v[seen] - v[f],
                    np.zeros((seen.size, 2, 2)),
                    ii,
                    v[f],
                    goal - x[f],
                    False,
                )
                err = float(np.linalg.norm(np.asarray(vd) - out.v_d[i]))
                # The controller's intermediate outputs for the estimated N^i.
                ids = [f if k == 99 else k for k in nb_ids]
                est = command_of(fp, x[ids] - x[i], v[ids] - v[i], goal - x[i])

                def vg(o: swarmfly.ControlOutput, a: int) -> np.ndarray:
                    return o.v_g[a] * np.array([np.cos(o.psi[a]), np.sin(o.psi[a])])

                bound = (
                    fp.kp * np.linalg.norm(est.r_d[0] - out.r_d[i])
                    + fp.kv * np.linalg.norm(est.r_d_dot[0] - out.r_d_dot[i])
                    + np.linalg.norm(vg(est, 0) - vg(out, i))
                )
                assert err <= bound + 1e-9
                assert err <= 2 * fp.v_max + 1e-9
                assert np.linalg.norm(np.asarray(vd) - est.v_d[0]) < 1e-12
                errs[h].append(err)
    print("\nhidden neighbours of i | cases | mean |dv_d| | p95 | max  [m/s]")
    means = []
    for h, e in errs.items():
        a = np.asarray(e)
        means.append(a.mean())
        print(f"  {h} | {a.size:4d} | {a.mean():.3f} | {np.quantile(a, 0.95):.3f} | {a.max():.3f}")
    assert max(errs[0]) < 1e-9
    assert all(len(errs[h]) >= 30 for h in errs)
    assert means[0] < means[1] < means[2] < means[3]
    assert max(max(e) for e in errs.values()) <= 2 * fp.v_max


def closed_loop_rms(
    seconds: float, seed: int, use_estimator: bool, n: int = 5, sensor_range: float = np.inf
) -> dict[str, float]:
    """Fly n UAVs without communication; RMS errors [m/s] against the true velocities.

    ``sensor_range``: a UAV observes only those within it (hidden neighbours-of-neighbours).

    Every UAV: noisy relative positions of all others (sigma 0.3 m + 2 % of the distance,
    isotropic, claimed honestly) at 10 Hz into its own NeighbourBank (own position and
    velocity known: its VIO); eq:control from the bank; Algorithm 1 on the bank's tracks,
    whose continued estimates go back into the bank as velocity measurements (h_v = 1). Plant:
    first-order response tau = 0.5 s after the acceleration limit, with a velocity
    disturbance. The goal turns by ~90 deg at half time (acceleration phases). Errors are
    collected after a 5 s warm-up.
    """
    rng = np.random.default_rng(seed)
    dt, tau = 0.1, 0.5
    ed = np.exp(-dt / tau)
    params = swarmfly.VelocityEstimatorParams(q1=ed, q2=1 - ed, dt_model=dt)
    fp = params.flocking
    controller = swarmfly.FlockingController(fp)
    est = swarmfly.VelocityEstimator(params, n_agents=n)
    banks = [swarmfly.NeighbourBank(swarmfly.NeighbourFilterParams()) for _ in range(n)]
    x = lattice(n, 13.0, 1.0, rng)
    x[:, 1] *= 1.0 if n <= 5 else 0.6  # a flatter block for larger swarms
    v = np.zeros((n, 2))
    cmd_prev = np.zeros((n, 2))
    e_est, e_bank, speed, sig = [], [], [], []
    steps = round(seconds / dt)
    for k in range(steps):
        t = k * dt
        goal = np.array([2000.0, 500.0]) if t < seconds / 2 else np.array([600.0, 2000.0])
        # Sense: relative positions into each UAV's bank (frame L = world axes; own x known).
        for a in range(n):
            for j in range(n):
                if j == a:
                    continue
                rel = x[j] - x[a]
                if np.linalg.norm(rel) > sensor_range:
                    continue
                s = 0.3 + 0.02 * np.linalg.norm(rel)
                sig.append(s)
                z = x[a] + rel + rng.normal(0.0, s, 2)
                banks[a].update_position(j, t, z, np.eye(2) * s * s)
            banks[a].predict(t)
        # Each UAV's surroundings model, relative to itself.
        rows = [(a, j) for a in range(n) for j in banks[a].ids]
        agent = np.array([r[0] for r in rows])
        ids = np.array([r[1] for r in rows])
        st = np.array([banks[a].state(j) for a, j in rows])
        cov = np.array([banks[a].covariance(j) for a, j in rows])
        p_rel = st[:, :2] - x[agent]
        v_rel = st[:, 2:4] - v[agent]
        out = controller.command(
            agent, p_rel, v_rel, cov[:, :2, :2], goal_rel=goal[None, :] - x, obs_id=ids
        )
        if use_estimator:
            ve = est.step(t, agent, ids, p_rel, v_rel, cov[:, :2, :2], v, goal[None, :] - x)
            for r, (a, j) in enumerate(rows):
                if not ve.restarted[r]:  # a restart is the bank's own velocity, as the stack
                    banks[a].update_velocity(j, t, ve.v[r], ve.R[r])
            if t >= 5.0:
                e_est.append(ve.v - v[ids])
        if t >= 5.0:
            e_bank.append(np.array([banks[a].state(j)[2:4] for a, j in rows]) - v[ids])
            speed.append(np.linalg.norm(v, axis=1).mean())
        raw = out.v_d
        # The first command limited from rest too, as every stack limits its own (and
        # Algorithm 1 a restarted estimate from the bank's velocity).
        cmd = swarmfly.limit_acceleration(fp, cmd_prev, raw, dt)
        x += dt * v
        v = ed * v + (1 - ed) * cmd + rng.normal(0.0, 0.02, size=v.shape)
        cmd_prev = cmd

    def rms(e: list[np.ndarray]) -> float:
        return float(np.sqrt(np.mean(np.concatenate(e) ** 2))) if e else float("nan")

    return {
        "estimate": rms(e_est),
        "bank": rms(e_bank),
        "speed": float(np.mean(speed)),
        "sensor_sigma": float(np.sqrt(np.mean(np.square(sig)))),
        "kp": fp.kp,
        "kv": fp.kv,
        "q1": ed,
        "disturbance_floor": 0.02 / np.sqrt(1 - ed**2),
    }


def test_closed_loop_without_communication_tracks_true_velocities() -> None:
    r = closed_loop_rms(30.0, seed=2, use_estimator=True)
    pos_only = closed_loop_rms(30.0, seed=2, use_estimator=False)
    # The bound, from the loop's own noise levels (no truth of the estimator's errors):
    # v_d^i differs from i's command by kp (error of r_d) + kv (error of r_d_dot). Each is
    # at most the difference of two UAVs' estimates of the same relative quantity, each
    # estimate no worse than the raw sensor (sigma_s) for positions and no worse than a
    # position-only bank (sigma_v, measured) for velocities: per axis
    #   sigma_vd <= 2 (kp sigma_s + kv sigma_v),
    # independent errors combined linearly (worst case). eq:ve averages white errors by
    # sqrt((1 - q1) / (1 + q1)); the plant disturbance is invisible to any command and adds
    # its stationary std in quadrature.
    sigma_vd = 2.0 * (r["kp"] * r["sensor_sigma"] + r["kv"] * pos_only["bank"])
    bound = np.hypot(sigma_vd * np.sqrt((1 - r["q1"]) / (1 + r["q1"])), r["disturbance_floor"])
    print(
        f"\nclosed loop, no communication, mean speed {r['speed']:.2f} m/s: RMS per axis of "
        f"Algorithm 1's v_e {r['estimate']:.3f} m/s (bound {bound:.3f}), of the bank fused "
        f"with it {r['bank']:.3f} m/s, of a position-only bank {pos_only['bank']:.3f} m/s"
    )
    assert r["speed"] > 3.0
    assert r["estimate"] < bound
    assert r["bank"] < pos_only["bank"]
    # Part of the neighbourhoods unobservable: 9 UAVs, each sees only those within 20 m, so
    # f misses some of its neighbours' neighbours. The error grows, the estimate still beats
    # differentiating positions.
    part = closed_loop_rms(30.0, seed=2, use_estimator=True, n=9, sensor_range=20.0)
    part_pos = closed_loop_rms(30.0, seed=2, use_estimator=False, n=9, sensor_range=20.0)
    print(
        f"9 UAVs, 20 m sensor range: RMS of v_e {part['estimate']:.3f} m/s, of the fused bank "
        f"{part['bank']:.3f} m/s, of a position-only bank {part_pos['bank']:.3f} m/s"
    )
    assert r["estimate"] < part["estimate"] < part_pos["bank"]
    assert part["bank"] < part_pos["bank"]


def test_estimator_keeps_state_and_handles_appearing_and_disappearing_uavs() -> None:
    params = swarmfly.VelocityEstimatorParams(max_gap=0.25)
    est = swarmfly.VelocityEstimator(params, n_agents=2)
    p = np.array([[13.0, 0.0], [6.5, 11.3], [-12.0, 3.0]])
    args = dict(
        obs_v=np.zeros((3, 2)),
        obs_p_cov=np.tile(np.eye(2) * 0.2, (3, 1, 1)),
        v_self=[[5.0, 0.0], [4.0, 1.0]],
        goal_rel=[[900.0, 0.0], [900.0, 50.0]],
    )
    out = est.step(0.0, [0, 0, 1], [1, 2, 7], p, **args)
    assert out.restarted.all()
    # A restart takes the bank's velocity (relative + own): here the observer's own velocity.
    np.testing.assert_allclose(out.v, [[5.0, 0.0], [5.0, 0.0], [4.0, 1.0]])
    assert est.ids(0) == [1, 2] and est.ids(1) == [7]
    out = est.step(0.1, [0, 0, 1], [1, 2, 7], p, **args)
    assert not out.restarted.any()
    # eq:ve with the command estimated at the previous step.
    assert np.all(np.linalg.eigvalsh(out.R) > 0)
    # id 2 disappears: kept for max_gap, then forgotten; reappearing restarts it.
    out = est.step(
        0.2,
        [0, 1],
        [1, 7],
        p[[0, 2]],
        **{**args, "obs_v": np.zeros((2, 2)), "obs_p_cov": np.tile(np.eye(2) * 0.2, (2, 1, 1))},
    )
    assert est.ids(0) == [1, 2]
    # A gap of 0.3 s > max_gap: 1 and 7 restart, 2 (last seen at 0.1 s) is forgotten.
    out = est.step(
        0.5,
        [0, 1],
        [1, 7],
        p[[0, 2]],
        **{**args, "obs_v": np.zeros((2, 2)), "obs_p_cov": np.tile(np.eye(2) * 0.2, (2, 1, 1))},
    )
    assert out.restarted.all()
    assert est.ids(0) == [1]
    out = est.step(0.6, [0, 0, 1], [1, 2, 7], p, **args)
    assert out.restarted.tolist() == [False, True, False]


def test_a_gap_of_exactly_max_gap_continues_with_stamps_built_by_adding_periods() -> None:
    # 0.1 + 0.1 + ... : the gap of 5 periods from the 8th comes out 0.5 + 1 ulp, above the
    # default max_gap 0.5, and the state had restarted; it continues, and a gap clearly over
    # max_gap still restarts.
    t = [0.0]
    for _ in range(13):
        t.append(t[-1] + 0.1)
    assert t[13] - t[8] > 0.5
    for t_last, t_next, restarted in ((t[8], t[13], False), (t[8], t[8] + 0.5 * (1 + 1e-6), True)):
        est = swarmfly.VelocityEstimator(swarmfly.VelocityEstimatorParams(), n_agents=1)
        args = dict(
            obs_v=np.zeros((1, 2)),
            obs_p_cov=np.eye(2)[None] * 0.2,
            v_self=[[5.0, 0.0]],
            goal_rel=[[900.0, 0.0]],
        )
        est.step(t_last, [0], [1], [[13.0, 0.0]], **args)
        out = est.step(t_next, [0], [1], [[13.0, 0.0]], **args)
        assert out.restarted.tolist() == [restarted], (t_last, t_next)


def test_estimator_bad_input_raises() -> None:
    with pytest.raises(ValueError, match="q1"):
        swarmfly.VelocityEstimatorParams(q1=1.0)
    with pytest.raises(ValueError, match="q2"):
        swarmfly.VelocityEstimatorParams(q2=-0.1)
    # A DC gain q2 / (1 - q1) above 10 (q2 = 1e300 sent the estimates to inf), on both sides;
    # the boundary itself is a valid eq:ve.
    with pytest.raises(ValueError, match=r"^q2: must be <= 10 \(1 - q1\)"):
        swarmfly.VelocityEstimatorParams(q1=0.8, q2=2.5)
    assert swarmfly.VelocityEstimatorParams(q1=0.5, q2=5.0).q2 == 5.0
    core = swarmfly.VelocityEstimatorParams().to_core()
    core.q2 = 1e300
    with pytest.raises(ValueError, match=r"^q2: must be <= 10 \(1 - q1\)"):
        core.validate()
    with pytest.raises(ValueError, match="focal_rule"):
        swarmfly.VelocityEstimatorParams(focal_rule="nearest")
    with pytest.raises(ValueError, match="model_sigma"):
        swarmfly.VelocityEstimatorParams(model_sigma=float("nan"))
    # 0 had been accepted, and eq:ve's covariance decayed to R = 1e-323 I, which the bank
    # refuses; at the smallest accepted sigma R settles, positive definite, as fed to a bank.
    for tiny in (0.0, 1e-10):
        with pytest.raises(ValueError, match=r"^model_sigma: must be (> 0|>= 1e-9)"):
            swarmfly.VelocityEstimatorParams(model_sigma=tiny)
    core = swarmfly.VelocityEstimatorParams().to_core()
    core.model_sigma = 0.0
    with pytest.raises(ValueError, match=r"^model_sigma: must be >= 1e-9"):
        core.validate()
    lo = swarmfly.VelocityEstimator(swarmfly.VelocityEstimatorParams(model_sigma=1e-9), n_agents=1)
    for k in range(1, 4001):
        r = lo.step(
            0.1 * k,
            obs_agent=[0],
            obs_id=[1],
            obs_p=[[10.0, 0.0]],
            obs_v=[[0.0, 0.0]],
            obs_p_cov=[np.eye(2)],
            v_self=[[0.0, 0.0]],
            goal_rel=[[100.0, 0.0]],
        )
    assert np.linalg.eigvalsh(r.R[0]).min() > 1e-20
    bank = swarmfly.NeighbourBank()
    bank.update_position(1, 399.9, [10.0, 0.0], np.eye(2))
    assert bank.update_velocity(1, 400.0, r.v[0], r.R[0]).status == swarmfly.UpdateStatus.APPLIED
    with pytest.raises(ValueError, match="n_agents"):
        swarmfly.VelocityEstimator(swarmfly.VelocityEstimatorParams(), n_agents=0)
    est = swarmfly.VelocityEstimator(swarmfly.VelocityEstimatorParams(), n_agents=2)
    good = dict(
        obs_agent=[0, 1],
        obs_id=[1, 2],
        obs_p=[[10.0, 0.0], [0.0, 10.0]],
        obs_v=np.zeros((2, 2)),
        obs_p_cov=np.tile(np.eye(2), (2, 1, 1)),
        v_self=np.zeros((2, 2)),
        goal_rel=np.ones((2, 2)) * 100,
    )
    cases = [
        ({"obs_agent": [0, 2]}, "obs_agent"),
        ({"obs_id": [1]}, "obs_id"),
        ({"obs_p": [[np.nan, 0.0], [0.0, 10.0]]}, "obs_p"),
        ({"obs_v": np.zeros((2, 3))}, "obs_v"),
        ({"obs_p_cov": np.tile([[1.0, 0.5], [0.2, 1.0]], (2, 1, 1))}, "p_cov"),
        ({"v_self": np.zeros((3, 2))}, "v_self"),
        ({"goal_rel": [[np.inf, 0.0], [0.0, 0.0]]}, "goal_rel"),
        ({"goal_rel": [[1e155, 0.0], [0.0, 0.0]]}, r"goal_rel: must be finite and at most 1e150"),
        (
            {"obs_v": [[0.0, 0.0], [0.0, 1e200]]},
            r"agent 1: obs\[0\]\.v: must be finite and at most 1e150",
        ),
        ({"goal_is_target": [1, 0]}, "goal_is_target"),
        ({"obs_agent": [0, 0], "obs_id": [1, 1]}, "duplicate id"),
        ({"obs_id": [1, -1]}, "self_id"),
        ({"obs_v_cov": np.zeros((2, 2, 2))}, "obs_v_cov"),
    ]
    for change, match in cases:
        with pytest.raises(ValueError, match=match):
            est.step(1.0, **{**good, **change})  # type: ignore[arg-type]
    assert est.ids(0) == [] and est.ids(1) == []  # nothing was stepped
    est.step(1.0, **good)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="t: must not decrease"):
        est.step(0.5, **good)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="t"):
        est.step(float("nan"), **good)  # type: ignore[arg-type]


def test_covariance_converges_to_model_error_plus_position_spread() -> None:
    # Fixed surroundings: eq:ve's covariance recursion P <- a P + (1 - a) g^2 P_d converges
    # to g^2 P_d; with exact positions P_d = model_sigma^2 I, with uncertain ones it is larger.
    p = np.array([[13.0, 0.0], [6.5, 11.3], [-6.5, 11.3]])

    def final_R(p_var: float) -> np.ndarray:
        params = swarmfly.VelocityEstimatorParams(
            model_sigma=0.2, limit_acceleration=False, spread_covariance=True
        )
        est = swarmfly.VelocityEstimator(params, n_agents=1)
        for k in range(200):
            out = est.step(
                0.1 * k,
                np.zeros(3, dtype=int),
                [1, 2, 3],
                p,
                np.zeros((3, 2)),
                np.tile(np.eye(2) * p_var, (3, 1, 1)),
                [[5.0, 0.0]],
                [[900.0, 40.0]],
            )
        return out.R

    gain = 0.1813 / (1 - 0.8187)
    np.testing.assert_allclose(
        final_R(0.0), np.tile(np.eye(2) * gain**2 * 0.04, (3, 1, 1)), atol=1e-9
    )
    R1 = final_R(1.0)
    assert np.all(np.linalg.eigvalsh(R1 - final_R(0.0)) > 1e-4)
    assert np.all(np.linalg.eigvalsh(R1) < 4 * 8.0**2)  # bounded by the speed limit's spread


def test_identification_experiment_recovers_the_plant_time_constant(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # The paper's offline procedure on a first-order plant: q1 = exp(-dt / tau), q2 = 1 - q1
    # up to the fit's own standard errors (5 of them), and a unit DC gain.
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).parents[2] / "experiments" / "identify_velocity_model.py"
    spec = importlib.util.spec_from_file_location("identify_velocity_model", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    fit = mod.main(["--short", "--tau", "0.4", "--seed", "3"])
    q1 = np.exp(-0.1 / 0.4)
    assert abs(fit.q1 - q1) < 5 * fit.q1_std
    assert abs(fit.q2 - (1 - q1)) < 5 * fit.q2_std
    assert fit.dc_gain == pytest.approx(1.0, abs=0.01)
    assert "q1 = " in capsys.readouterr().out


def test_estimate_desired_velocity_bad_input_raises() -> None:
    params = swarmfly.VelocityEstimatorParams()
    good = dict(
        obs_id=[1, 2],
        obs_p=[[10.0, 0.0], [0.0, 10.0]],
        obs_v=np.zeros((2, 2)),
        obs_p_cov=np.zeros((2, 2, 2)),
        i=0,
        v_self=[1.0, 0.0],
        goal_rel=[100.0, 0.0],
    )
    vd, nb, _ = swarmfly.estimate_desired_velocity(params, **good)  # type: ignore[arg-type]
    assert vd.shape == (2,) and 2 in nb
    for change, match in [
        ({"i": 2}, "i"),
        ({"i": -1}, "i"),
        ({"obs_p": [[10.0, 0.0]]}, "obs_p"),
        ({"goal_rel": [np.nan, 0.0]}, "goal_rel"),
        ({"obs_id": [1, 1]}, "duplicate"),
        ({"obs_p_cov": -np.ones((2, 2, 2))}, "obs_p_cov"),
    ]:
        with pytest.raises(ValueError, match=match):
            swarmfly.estimate_desired_velocity(params, **{**good, **change})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="flocking"):
        swarmfly.VelocityEstimatorParams(flocking="fast")  # type: ignore[arg-type]


def test_variable_period_uses_the_same_continuous_model() -> None:
    # A static scene gives a constant v_d; one step of 0.2 s must equal two of 0.1 s:
    # q1^2 v + q2 (1 + q1) v_d  ==  q1' v + g (1 - q1') v_d  with q1' = q1^2, g = q2 / (1 - q1).
    p = np.array([[13.0, 0.0], [6.5, 11.3]])
    common = dict(
        obs_v=np.array([[1.0, -2.0], [0.5, 0.0]]),
        obs_p_cov=np.tile(np.eye(2) * 0.1, (2, 1, 1)),
        v_self=[[5.0, 0.0]],
        goal_rel=[[900.0, 40.0]],
    )
    params = swarmfly.VelocityEstimatorParams(q1=0.7, q2=0.25, limit_acceleration=False)
    fine = swarmfly.VelocityEstimator(params, 1)
    coarse = swarmfly.VelocityEstimator(params, 1)
    for t in (0.0, 0.1, 0.2):
        a = fine.step(t, [0, 0], [1, 2], p, **common)
    coarse.step(0.0, [0, 0], [1, 2], p, **common)
    b = coarse.step(0.2, [0, 0], [1, 2], p, **common)
    np.testing.assert_allclose(a.v, b.v, atol=1e-12)
    v0 = common["obs_v"] + [5.0, 0.0]
    np.testing.assert_allclose(a.v, 0.49 * v0 + 0.25 * 1.7 * a.v_d, atol=1e-12)


def test_params_from_a_config_table() -> None:
    from swarmfly._validate import dataclass_from_dict

    p = dataclass_from_dict(
        swarmfly.VelocityEstimatorParams,
        {"q1": 0.7, "q2": 0.3, "flocking": {"v_D": 3.0}, "focal_rule": "candidate"},
    )
    assert p.flocking.v_D == 3.0 and p.to_core().focal_rule == swarmfly._core.FocalRule.Candidate
    with pytest.raises(KeyError, match="q3"):
        dataclass_from_dict(swarmfly.VelocityEstimatorParams, {"q3": 1.0})
    with pytest.raises(ValueError, match="q1"):
        dataclass_from_dict(swarmfly.VelocityEstimatorParams, {"q1": 1.5})


def test_integer_and_flag_inputs_are_checked_exactly() -> None:
    """self_id went through float(): 2**62 + 1 became 2**62 (another id) and 2**70 reached
    pybind11; n_agents beyond the core's range and non-bool flags must name the field."""
    assert swarmfly.VelocityEstimatorParams(self_id=2**62 + 1).self_id == 2**62 + 1
    assert swarmfly.VelocityEstimatorParams(self_id=2**62 + 1).to_core().self_id == 2**62 + 1
    with pytest.raises(ValueError, match=r"^self_id: must be an integer in \[-9223372036854775808"):
        swarmfly.VelocityEstimatorParams(self_id=2**70)
    with pytest.raises(ValueError, match=r"^n_agents: must be an integer in \[1, 2147483647\]"):
        swarmfly.VelocityEstimator(swarmfly.VelocityEstimatorParams(), n_agents=2**40)
    with pytest.raises(ValueError, match=r"^spread_covariance: must be a bool, got 'False'"):
        swarmfly.VelocityEstimatorParams(spread_covariance="False")
