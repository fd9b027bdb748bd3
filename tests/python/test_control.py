"""Tests of the flocking controller (eq:control, eq:position_error, eq:weight, eq:vg), the
neighbour selection, the blind-spot heading and the Vásárhelyi baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest

import swarmfly
from swarmfly._validate import dataclass_from_dict
from swarmfly.reference import control as ref

PRM = swarmfly.FlockingParams()
CTL = swarmfly.FlockingController(PRM)
SAFETY_DISTANCE = 5.0  # [m] closed loop: no pair closer (documented in docs/model/controller.md)


def all_pairs(x: np.ndarray, v: np.ndarray | None = None):
    """Every agent observes every other one: rows (agent, rel p, rel v)."""
    n = len(x)
    ii, jj = np.where(~np.eye(n, dtype=bool))
    v = np.zeros_like(x) if v is None else v
    return ii, x[jj] - x[ii], v[jj] - v[ii], jj


def lattice(rows: int, cols: int, d: float) -> np.ndarray:
    """Triangular lattice with spacing d (a rows x cols parallelogram patch)."""
    return np.array(
        [[d * (c + 0.5 * r), d * r * math.sqrt(3) / 2] for r in range(rows) for c in range(cols)]
    )


def one(p, v=None, cov=None, goal=(100.0, 0.0), target=False, ctl=CTL):
    p = np.asarray(p, float).reshape(-1, 2)
    m = len(p)
    v = np.zeros((m, 2)) if v is None else np.asarray(v, float).reshape(-1, 2)
    return ctl.command(
        np.zeros(m, int), p, v, cov, goal_rel=np.asarray(goal, float)[None], goal_is_target=target
    )


# --- eq:position_error: a perfect lattice is an equilibrium --------------------------------


@pytest.mark.parametrize("angle", [0.0, 0.7, 2.0])
def test_triangular_lattice_is_equilibrium(angle: float) -> None:
    c, s = math.cos(angle), math.sin(angle)
    x = lattice(6, 7, PRM.d_des) @ np.array([[c, s], [-s, c]])
    ii, rel, relv, _ = all_pairs(x)
    goal = x.mean(0) + 500.0 * np.array([math.cos(angle + 0.3), math.sin(angle + 0.3)])
    out = CTL.command(ii, rel, relv, goal_rel=goal - x)
    interior = out.n_selected == 6
    assert interior.sum() >= 20
    # Every agent -- interior (6 neighbours) and edge ones -- sits where the rules want it.
    assert np.abs(out.r_d).max() < 1e-9
    assert np.abs(out.r_d_dot).max() < 1e-9
    # N of an interior agent is its first ring: all at d_des (Gabriel drops the second ring).
    d = np.linalg.norm(rel[out.selected], axis=1)
    np.testing.assert_allclose(d, PRM.d_des, rtol=1e-12)
    # Then v_d is the pure group velocity along Psi.
    vg = np.stack([np.cos(out.psi), np.sin(out.psi)], 1) * PRM.v_D
    np.testing.assert_allclose(out.v_d, vg, atol=1e-9)


def test_lattice_perturbation_is_corrected() -> None:
    x = lattice(5, 5, PRM.d_des)
    k = 12  # an interior agent
    for delta in ([1.5, 0.0], [0.0, -2.0], [-1.0, 1.0]):
        y = x.copy()
        y[k] += delta
        ii, rel, relv, _ = all_pairs(y)
        out = CTL.command(ii, rel, relv, goal_rel=np.tile([0.0, 1e4], (len(y), 1)) - y)
        # r_d of the displaced agent points back to its lattice site
        assert out.r_d[k] @ -np.asarray(delta) > 0.5 * np.linalg.norm(delta)


# --- eq:weight -------------------------------------------------------------------------------


@pytest.mark.parametrize("form", ["von_mises", "linear"])
def test_weights_property(form: str) -> None:
    rng = np.random.default_rng(3)
    prm = PRM.replace(weight_form=form, weight_kappa=float(rng.uniform(0.3, 3.0)))
    for _ in range(300):
        k = int(rng.integers(1, 9))
        phi = rng.uniform(-3 * np.pi, 3 * np.pi, k)  # deliberately unwrapped
        psi = float(rng.uniform(-3 * np.pi, 3 * np.pi))
        w = swarmfly.neighbour_weights(prm, phi, psi)
        assert w.shape == (k,)
        assert abs(w.sum() - 1.0) < 1e-12
        assert np.all(w > 0)
        theta = np.abs(np.angle(np.exp(1j * (phi - psi))))
        o = np.argsort(theta)
        gaps = np.diff(theta[o])
        falls = np.diff(w[o])
        assert np.all(falls[gaps > 1e-9] < 0)  # strictly lower for a larger theta
        np.testing.assert_allclose(w, ref.weights(prm, phi, psi), atol=1e-12)


def test_weights_wrap_across_pi() -> None:
    # Bearings just either side of the +-pi cut, Psi = pi: equal angles, equal weights,
    # both heavier than a bearing at 90 degrees from Psi.
    w = swarmfly.neighbour_weights(PRM, [np.pi - 0.1, -np.pi + 0.1, np.pi / 2 + np.pi], np.pi)
    assert abs(w[0] - w[1]) < 1e-12 and w[0] > w[2]


# --- eq:vg -----------------------------------------------------------------------------------


def test_group_speed_exact_values() -> None:
    p = swarmfly.FlockingParams(v_D=5.0, d_min=8.0, d_max=30.0)  # not the defaults
    assert swarmfly.group_speed(p, 0.0) == 0.0
    assert swarmfly.group_speed(p, 8.0) == 0.0
    assert swarmfly.group_speed(p, 19.0) == pytest.approx(2.5, abs=1e-15)
    assert swarmfly.group_speed(p, 13.5) == pytest.approx(1.25, abs=1e-15)
    assert swarmfly.group_speed(p, 30.0) == pytest.approx(5.0, abs=1e-15)
    assert swarmfly.group_speed(p, 30.0 + 1e-9) == 5.0
    assert swarmfly.group_speed(p, 1e6) == 5.0
    # The command with an empty neighbourhood carries exactly |v_G| toward the goal.
    ctl = swarmfly.FlockingController(p)
    for r, want in [(0.0, 0.0), (5.0, 0.0), (8.0, 0.0), (19.0, 2.5), (30.0, 5.0), (500.0, 5.0)]:
        g = r * np.array([[0.6, -0.8]])
        out = ctl.command(np.zeros(0, int), np.zeros((0, 2)), goal_rel=g)
        assert out.v_g[0] == pytest.approx(want, abs=1e-12)
        np.testing.assert_allclose(out.v_d[0], want * np.array([0.6, -0.8]), atol=1e-12)


# --- symmetry ----------------------------------------------------------------------------------


def test_mirror_symmetric_neighbourhood_gives_symmetric_command() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        half = rng.uniform([-25, 2], [25, 25], (int(rng.integers(1, 4)), 2))
        p = np.vstack([half, half * [1, -1]])
        if rng.random() < 0.5:  # one on the axis
            p = np.vstack([p, [rng.uniform(-25, 25), 0.0]])
        vh = rng.normal(0, 2, (len(half), 2))
        v = np.vstack(
            [vh, vh * [1, -1]] + ([[[rng.normal(), 0.0]]] if len(p) > 2 * len(half) else [])
        )
        v = v.reshape(-1, 2)
        out = one(p, v, goal=(rng.uniform(-200, 200), 0.0))
        assert abs(out.v_d[0, 1]) < 1e-9
        assert abs(out.r_d[0, 1]) < 1e-9


def test_mirror_and_rotation_equivariance() -> None:
    rng = np.random.default_rng(6)
    for _ in range(200):
        m = int(rng.integers(0, 8))
        p = rng.uniform(-28, 28, (m, 2))
        v = rng.normal(0, 2, (m, 2))
        goal = rng.uniform(-150, 150, 2)
        a = one(p, v, goal=goal)
        F = np.diag([1.0, -1.0])
        b = one(p @ F, v @ F, goal=goal @ F)
        np.testing.assert_allclose(b.v_d[0], a.v_d[0] @ F, atol=1e-9)
        assert abs(ref.wrap(b.heading[0] + a.heading[0])) < 1e-9
        t = rng.uniform(-np.pi, np.pi)
        Rt = np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]])  # row-vector rotation
        c = one(p @ Rt, v @ Rt, goal=goal @ Rt)
        np.testing.assert_allclose(c.v_d[0], a.v_d[0] @ Rt, atol=1e-9)
        assert abs(ref.wrap(c.psi[0] - a.psi[0] - t)) < 1e-9


# --- special neighbourhoods ---------------------------------------------------------------------


def test_empty_neighbourhood_is_pure_group_velocity() -> None:
    rng = np.random.default_rng(7)
    # Only untrusted or out-of-range tracks: N is empty.
    p = np.array([[8.0, 1.0], [PRM.perception_radius + 1.0, 0.0]])
    cov = np.array([np.eye(2) * (PRM.max_position_sigma + 0.5) ** 2, np.eye(2)])
    for _ in range(50):
        goal = rng.uniform(-300, 300, 2)
        out = one(p, rng.normal(0, 3, (2, 2)), cov, goal=goal)
        assert out.n_selected[0] == 0
        r = np.linalg.norm(goal)
        np.testing.assert_allclose(out.v_d[0], swarmfly.group_speed(PRM, r) * goal / r, atol=1e-12)
        assert abs(out.psi[0] - math.atan2(goal[1], goal[0])) < 1e-12


def test_target_inside_d_min_is_never_approached() -> None:
    rng = np.random.default_rng(8)
    for _ in range(300):
        m = int(rng.integers(0, 6))
        p = rng.uniform(-30, 30, (m, 2))
        v = rng.normal(0, 4, (m, 2))
        r = rng.uniform(0.5, PRM.d_min)
        a = rng.uniform(-np.pi, np.pi)
        u = np.array([np.cos(a), np.sin(a)])
        out = one(p, v, goal=r * u, target=True)
        assert out.target_in_n[0]
        assert out.v_g[0] == 0.0
        assert out.v_d[0] @ u <= 1e-12
        assert out.target_weight[0] > 0
        assert abs(out.weight.sum() + out.target_weight[0] - 1.0) < 1e-12
    # A static goal inside d_min does not join N (only v_G = 0).
    out = one([[13.0, 0.0]], goal=(3.0, 0.0), target=False)
    assert not out.target_in_n[0] and out.v_g[0] == 0.0


def test_command_limits() -> None:
    rng = np.random.default_rng(9)
    prm = PRM.replace(kp=3.0, kv=2.0, v_max=6.0, a_max=2.0)
    ctl = swarmfly.FlockingController(prm)
    hit = 0
    for _ in range(300):
        m = int(rng.integers(1, 7))
        p = rng.uniform(-30, 30, (m, 2))
        out = one(p, rng.normal(0, 8, (m, 2)), goal=rng.uniform(-300, 300, 2), ctl=ctl)
        speed = np.linalg.norm(out.v_d[0])
        assert speed <= prm.v_max * (1 + 1e-12)
        hit += bool(out.speed_limited[0])
        assert out.speed_limited[0] == (abs(speed - prm.v_max) < 1e-9)
    assert hit > 20  # the limit was exercised
    v_prev = rng.normal(0, 4, (500, 2))
    v_new = rng.normal(0, 4, (500, 2))
    dt = 0.1
    lim = ctl.limit_acceleration(v_prev, v_new, dt)
    step = np.linalg.norm(lim - v_prev, axis=1)
    assert np.all(step <= prm.a_max * dt * (1 + 1e-12))
    core = prm.to_core()
    for k in range(20):  # the NumPy-vectorised clamp equals the C++ limit_acceleration
        want = swarmfly._core.limit_acceleration(core, v_prev[k], v_new[k], dt)
        np.testing.assert_allclose(lim[k], want, atol=1e-12)
    small = np.linalg.norm(v_new - v_prev, axis=1) <= prm.a_max * dt
    np.testing.assert_array_equal(lim[small], v_new[small])
    # the clamped step keeps the direction of the requested change
    d = v_new - v_prev
    cross = d[:, 0] * (lim - v_prev)[:, 1] - d[:, 1] * (lim - v_prev)[:, 0]
    assert np.abs(cross).max() < 1e-9


def test_emergency_separation() -> None:
    rng = np.random.default_rng(16)
    off = swarmfly.FlockingController(PRM.replace(safety_distance=0.0))
    for _ in range(100):
        m = int(rng.integers(1, 5))
        p = rng.uniform(-20, 20, (m, 2))
        a = rng.uniform(-np.pi, np.pi)
        close = rng.uniform(0.5, PRM.safety_distance) * np.array([np.cos(a), np.sin(a)])
        p = np.vstack([p[np.linalg.norm(p, axis=1) > PRM.safety_distance], close])
        goal = rng.uniform(-40, 40, 2)
        on_, off_ = one(p, goal=goal), one(p, goal=goal, ctl=off)
        if on_.speed_limited[0] or off_.speed_limited[0]:
            continue
        d = np.linalg.norm(close)
        push = -PRM.safety_gain * (PRM.safety_distance - d) * close / d
        np.testing.assert_allclose(on_.v_d[0] - off_.v_d[0], push, atol=1e-12)
        assert on_.safety_active[0] and not off_.safety_active[0]
    # inactive in the lattice (every distance >= d_des)
    x = lattice(4, 4, PRM.d_des)
    ii, rel, relv, _ = all_pairs(x)
    assert not CTL.command(ii, rel, relv, goal_rel=np.tile([1e3, 0.0], (16, 1))).safety_active.any()


# --- neighbour selection and geometric rules --------------------------------------------------


def test_selection_rules() -> None:
    # A UAV straight behind a nearer one is shadowed (Gabriel); an uncertain one is ignored;
    # k caps |N|; the order is by distance.
    p = np.array([[12.0, 0.0], [25.0, 0.5], [0.0, 13.0], [-14.0, 0.0], [0.0, -11.0]])
    cov = np.zeros((5, 2, 2))
    cov[3] = np.eye(2) * 25.0  # sigma 5 m > 4 m
    sel = swarmfly.select_neighbours(PRM, p, cov)
    assert sel.tolist() == [4, 0, 2]
    assert swarmfly.select_neighbours(PRM.replace(k_neighbours=2), p, cov).tolist() == [4, 0]
    # Without the Gabriel rule the shadowed one is still dropped by the angular separation.
    assert 1 not in swarmfly.select_neighbours(PRM.replace(gabriel=False), p, cov).tolist()
    # Random: C++ selection == reference selection.
    rng = np.random.default_rng(10)
    for _ in range(200):
        m = int(rng.integers(0, 10))
        q = rng.uniform(-35, 35, (m, 2))
        c = np.array([np.eye(2) * s**2 for s in rng.uniform(0.1, 5, m)]).reshape(m, 2, 2)
        assert swarmfly.select_neighbours(PRM, q, c).tolist() == ref.select(PRM, q, c)


def test_triangle_apex_construction() -> None:
    rng = np.random.default_rng(11)
    d = PRM.d_des
    for _ in range(200):
        pi = rng.uniform(-20, 20, 2)
        pj = pi + rng.uniform(1, 1.9 * d) * np.array(
            [np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)]
        )
        q, _ = ref.g_triangle(d, pi, np.zeros(2), pj, np.zeros(2))
        # legs of length d_des, apex on the focal UAV's (origin's) side of the base
        assert abs(np.linalg.norm(q - pi) - d) < 1e-9 and abs(np.linalg.norm(q - pj) - d) < 1e-9
        b = pj - pi
        side_q = b[0] * (q - pi)[1] - b[1] * (q - pi)[0]
        side_0 = b[0] * (-pi)[1] - b[1] * (-pi)[0]
        assert side_q * side_0 >= 0
    assert (
        ref.g_triangle(
            d, np.array([0.0, 10.0]), np.zeros(2), np.array([2.1 * d, 10.0]), np.zeros(2)
        )
        is None
    )


def test_rule_derivatives_match_finite_differences() -> None:
    rng = np.random.default_rng(12)
    h = 1e-6
    for _ in range(100):
        pi, pj = rng.uniform(-15, 15, (2, 2))
        vi, vj = rng.normal(0, 2, (2, 2))
        if (
            not 1.0 < np.linalg.norm(pj - pi) < 1.9 * PRM.d_des
            or min(np.linalg.norm(pi), np.linalg.norm(pj)) < 1
        ):
            continue
        _, qd = ref.g_triangle(PRM.d_des, pi, vi, pj, vj)
        qp, _ = ref.g_triangle(PRM.d_des, pi + h * vi, vi, pj + h * vj, vj)
        qm, _ = ref.g_triangle(PRM.d_des, pi - h * vi, vi, pj - h * vj, vj)
        np.testing.assert_allclose(qd, (qp - qm) / (2 * h), atol=1e-5)
        _, gd = ref.g_distance(PRM.d_des, pi, vi)
        gp, _ = ref.g_distance(PRM.d_des, pi + h * vi, vi)
        gm, _ = ref.g_distance(PRM.d_des, pi - h * vi, vi)
        np.testing.assert_allclose(gd, (gp - gm) / (2 * h), atol=1e-5)


# --- C++ == NumPy reference -------------------------------------------------------------------


@pytest.mark.parametrize("form", ["von_mises", "linear"])
def test_cpp_matches_reference(form: str) -> None:
    rng = np.random.default_rng(13)
    prm = PRM.replace(weight_form=form)
    n = 300
    ms = rng.integers(0, 9, n)
    agent = np.repeat(np.arange(n), ms)
    m = len(agent)
    p = rng.uniform(-32, 32, (m, 2))
    v = rng.normal(0, 2, (m, 2))
    cov = np.array([np.eye(2) * s**2 for s in rng.uniform(0.01, 5, m)])
    goal = rng.uniform(-80, 80, (n, 2))
    near = rng.random(n) < 0.3
    goal[near] *= (rng.uniform(0, prm.d_min, near.sum()) / np.linalg.norm(goal[near], axis=1))[
        :, None
    ]
    tgt = rng.random(n) < 0.5
    out = swarmfly.FlockingController(prm).command(
        agent, p, v, cov, goal_rel=goal, goal_is_target=tgt
    )
    for i in range(n):
        rows = np.flatnonzero(agent == i)
        r = ref.flocking_command(prm, p[rows], v[rows], cov[rows], goal[i], bool(tgt[i]))
        np.testing.assert_allclose(out.v_d[i], r.v_d, atol=1e-9)
        np.testing.assert_allclose(out.r_d[i], r.r_d, atol=1e-9)
        np.testing.assert_allclose(out.r_d_dot[i], r.r_d_dot, atol=1e-9)
        assert abs(ref.wrap(out.heading[i] - r.heading)) < 1e-9
        assert abs(ref.wrap(out.psi[i] - r.psi)) < 1e-9
        assert out.v_g[i] == pytest.approx(r.v_g, abs=1e-12)
        assert bool(out.target_in_n[i]) == r.target_in_n
        sel = rows[r.selected]
        assert sorted(np.flatnonzero(out.selected[rows]).tolist()) == sorted(r.selected)
        np.testing.assert_allclose(out.weight[sel], r.weights, atol=1e-12)
        np.testing.assert_array_equal(out.rule[sel], r.rules)


@pytest.mark.parametrize(
    "change",
    [
        {},
        {"triangle_angle_deg": 60.0},
        {"triangle_angle_deg": 120.0},
        {"min_angular_separation_deg": 30.0},
        {"min_angular_separation_deg": 60.0, "gabriel": False},
    ],
    ids=["default", "tri60", "tri120", "sep30", "sep60-nogabriel"],
)
def test_cpp_matches_reference_on_exact_lattices(change: dict) -> None:
    # Exact 13 m lattice sub-sets: pair distances sit exactly at lattice values (13, 22.5, 26,
    # ...) and bearing differences at multiples of 30 deg, where a threshold would be decided
    # by the last bit of a norm. The triangle's base bound (1.932 d_des = 25.1 m) is at no
    # lattice distance, and angles within 1e-9 rad of an angular threshold count on its
    # inclusive side in both codes, so they agree. Before (bound 2 d_des = 26 m, exact angle
    # tests), 58 / 112 / 22 of these 200 neighbourhoods differed by up to 14.6 / 7.0 / 3.5 m/s
    # (default / tri60 / tri120; np.linalg.norm gave 25.999999999999996 for 26).
    prm = PRM.replace(**change)
    rng = np.random.default_rng(5)
    a, b = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3))
    lattice = np.stack([13.0 * (a + 0.5 * b), 13.0 * (np.sqrt(3) / 2) * b], -1).reshape(-1, 2)
    lattice = lattice[np.linalg.norm(lattice, axis=1) > 1e-9]
    ctl = swarmfly.FlockingController(prm)
    for _ in range(200):
        p = lattice[rng.permutation(len(lattice))[: rng.integers(3, 12)]]
        m = len(p)
        v = rng.normal(0, 1.5, (m, 2))
        cov = np.array([np.eye(2) * s for s in rng.uniform(0, 3, m)])
        g = rng.uniform(-60, 60, 2)
        out = ctl.command(np.zeros(m, int), p, v, cov, goal_rel=[g])
        r = ref.flocking_command(prm, p, v, cov, g, False)
        np.testing.assert_allclose(out.v_d[0], r.v_d, atol=1e-9)
        np.testing.assert_allclose(out.r_d_dot[0], r.r_d_dot, atol=1e-9)


def test_triangle_rule_stays_bounded_as_its_base_stretches() -> None:
    # Two neighbours 89.8 deg apart drifting apart at 1 m/s: as their base L grows towards
    # 2 d_des the apex velocity h_dot = -L L_dot / (4 h) would grow without bound (1.8e3 m/s
    # at L = 2 d_des - 1e-6 before the base bound). With it, the triangle hands over to the
    # distance rule at 1.932 d_des and r_d_dot stays of the order of the neighbours' speeds.
    ctl = swarmfly.FlockingController(PRM)
    a = np.deg2rad(44.9)
    worst, rules = 0.0, set()
    for L in np.concatenate([np.linspace(20.0, 26.0, 301), 26.0 - np.logspace(-1, -9, 9)]):
        r = (L / 2) / np.sin(a)
        p = np.array([[r * np.cos(a), r * np.sin(a)], [r * np.cos(a), -r * np.sin(a)]])
        v = np.array([[0.0, 0.5], [0.0, -0.5]])
        out = ctl.command([0, 0], p, v, goal_rel=[[100.0, 0.0]])
        worst = max(worst, float(np.linalg.norm(out.r_d_dot[0])))
        rules.add(tuple(out.rule.tolist()))
        if L >= 1.9318516525781366 * PRM.d_des:
            assert out.rule.tolist() == [0, 0], L  # distance rule for both
    assert {(1, 1), (0, 0)} <= rules  # both regimes were crossed
    assert worst < 5.0, worst


def test_vasarhelyi_matches_reference() -> None:
    rng = np.random.default_rng(14)
    prm = swarmfly.VasarhelyiParams(goal_weight=0.6, r0_frict=10.0)
    n = 200
    ms = rng.integers(0, 7, n)
    agent = np.repeat(np.arange(n), ms)
    m = len(agent)
    p = rng.uniform(-35, 35, (m, 2))
    v = rng.normal(0, 4, (m, 2))
    goal = rng.uniform(-60, 60, (n, 2))
    own = rng.normal(0, 3, (n, 2))
    tgt = rng.random(n) < 0.5
    out = swarmfly.VasarhelyiController(prm).command(
        agent, p, v, goal_rel=goal, own_velocity=own, goal_is_target=tgt
    )
    for i in range(n):
        rows = np.flatnonzero(agent == i)
        r = ref.vasarhelyi_command(prm, p[rows], v[rows], goal[i], own[i], bool(tgt[i]))
        np.testing.assert_allclose(out.v_d[i], r.v_d, atol=1e-9)
        np.testing.assert_allclose(out.r_d[i], r.r_d, atol=1e-9)
        np.testing.assert_allclose(out.r_d_dot[i], r.r_d_dot, atol=1e-9)
        assert abs(ref.wrap(out.heading[i] - r.heading)) < 1e-9
    assert np.all(np.linalg.norm(out.v_d, axis=1) <= prm.v_max * (1 + 1e-12))


def test_braking_curve_values() -> None:
    a, p = 4.16, 3.2
    assert swarmfly.braking_curve(-1.0, a, p) == 0.0
    assert swarmfly.braking_curve(0.1, a, p) == pytest.approx(0.32)  # linear part: r p
    r = 2.0  # r p = 6.4 > a / p = 1.3: square-root part
    assert swarmfly.braking_curve(r, a, p) == pytest.approx(math.sqrt(2 * a * r - a * a / p**2))
    rb = a / p**2  # the two parts meet continuously at r p = a / p
    assert swarmfly.braking_curve(rb * (1 - 1e-12), a, p) == pytest.approx(
        swarmfly.braking_curve(rb * (1 + 1e-12), a, p), rel=1e-9
    )


# --- heading: keep neighbours out of the blind spot -------------------------------------------


def test_heading_keeps_neighbours_out_of_blind_spot() -> None:
    rng = np.random.default_rng(15)
    half = math.radians((360.0 - PRM.fov_deg) / 2 + PRM.blind_margin_deg)
    moved = 0
    for _ in range(300):
        m = int(rng.integers(1, 6))  # <= 5 neighbours: an admissible heading always exists
        a = rng.uniform(-np.pi, np.pi, m)
        p = rng.uniform(3, PRM.heading_radius, m)[:, None] * np.stack([np.cos(a), np.sin(a)], 1)
        out = one(p, goal=rng.uniform(-200, 200, 2))
        h = out.heading[0]
        rear = [abs(ref.wrap(math.atan2(q[1], q[0]) - h - math.pi)) for q in p]
        assert min(rear) >= half - 1e-9
        # it stays on Psi whenever Psi is already fine, and turns as little as needed
        rear_psi = [abs(ref.wrap(math.atan2(q[1], q[0]) - out.psi[0] - math.pi)) for q in p]
        if min(rear_psi) >= half:
            assert abs(ref.wrap(h - out.psi[0])) < 1e-12
        else:
            moved += 1
            for dh in np.linspace(-1, 1, 41) * abs(ref.wrap(h - out.psi[0])) * 0.999:
                hh = out.psi[0] + dh
                assert min(abs(ref.wrap(math.atan2(q[1], q[0]) - hh - math.pi)) for q in p) < half
    assert moved > 10


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("kp", -1.0),
        ("kv", -0.1),
        ("d_des", 0.0),
        ("d_min", -1.0),
        ("d_min", 33.0),
        ("d_max", 5.0),
        ("v_max", float("nan")),
        ("k_neighbours", 0),
        ("k_neighbours", 2.5),
        ("weight_form", "gauss"),
        ("weight_rear_ratio", 1.0),
        ("fov_deg", 400.0),
        ("perception_radius", -3.0),
        ("gabriel", "yes"),
        ("safety_distance", -1.0),
        ("safety_gain", -0.5),
        ("v_D", 8.5),  # above the default v_max = 8: the clipped command never reaches it
        ("weight_kappa", 301.0),  # exp(-2 kappa) underflows beyond ~372: a zero rear weight
    ],
)
def test_bad_params(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        swarmfly.FlockingParams(**{field: value})


def test_bad_params_cpp_side_and_unknown_keys() -> None:
    core = PRM.to_core()
    core.d_min = 40.0
    with pytest.raises(ValueError, match="d_min"):
        core.validate()
    with pytest.raises(KeyError, match="k_nearest"):
        dataclass_from_dict(swarmfly.FlockingParams, {"k_nearest": 3})
    core = PRM.to_core()
    core.v_max = PRM.v_D - 0.5
    with pytest.raises(ValueError, match="v_D: must be <= v_max"):
        core.validate()
    core.v_max = PRM.v_D  # equal is a group flying at its limit: allowed
    core.validate()
    core = PRM.to_core()
    core.d_des = 1e300  # the law's products overflow: refused on the core side too
    with pytest.raises(ValueError, match=r"^d_des: must be <= 1e150"):
        core.validate()
    core = PRM.to_core()
    core.weight_kappa = 400.0  # the rear weight exp(-800) is 0: refused naming the field
    with pytest.raises(ValueError, match=r"^weight_kappa: must be <= 300"):
        core.validate()
    # At the bound the weights are still eq:weight's: positive, summing to 1, falling with theta.
    w = swarmfly.neighbour_weights(PRM.replace(weight_kappa=300.0), [0.0, 1.0, np.pi], 0.0)
    assert np.all(w > 0.0) and abs(w.sum() - 1.0) < 1e-12 and w[0] > w[1] > w[2]
    with pytest.raises(ValueError, match="v_D"):
        swarmfly.FlockingParams(v_D=5.0, v_max=4.0)
    with pytest.raises(ValueError, match="p_rep"):
        swarmfly.VasarhelyiParams(p_rep=-1.0)
    with pytest.raises(ValueError, match="d_min"):
        swarmfly.VasarhelyiParams(d_min=50.0)
    with pytest.raises(ValueError, match="params"):
        swarmfly.FlockingController(swarmfly.VasarhelyiParams())  # type: ignore[arg-type]


def test_far_goal_inside_the_magnitude_bound_still_steers_towards_it() -> None:
    # The goal term is a direction: goals 1e12 and 1e149 m straight ahead (both far beyond the
    # neighbours) give the same command, pointing ahead. Above the bound the call is refused.
    p = np.array([[10.0, 0.0], [0.0, 12.0]])
    z = np.zeros(2, int)
    near = CTL.command(z, p, goal_rel=[[1e12, 0.0]]).v_d
    far = CTL.command(z, p, goal_rel=[[1e149, 0.0]]).v_d
    np.testing.assert_allclose(far, near, rtol=1e-9, atol=1e-9)
    assert far[0, 0] > 0.0


@pytest.mark.parametrize(
    "kind, change",
    [
        ("flocking", {"kp": 1e100, "d_des": 1e100}),
        ("flocking", {"kv": 1e100, "d_des": 1e100}),
        ("flocking", {"safety_gain": 1e100, "safety_distance": 1e100}),
        ("vasarhelyi", {"p_rep": 1e100, "r0_rep": 1e100}),
    ],
)
def test_a_command_whose_square_overflows_is_still_cut_to_v_max(kind: str, change: dict) -> None:
    # Two gains each within the 1e150 bound multiply to 1e200: the command's squared norm
    # overflows, and v * (v_max / inf) had been a zero command in silence. It is v_max long, in
    # the command's direction (the law's own terms, reported beside it), as in the reference.
    p = np.array([[3.0, 1.0], [-2.0, 4.0], [8.0, -6.0]])
    v = np.array([[1.0, 0.0], [0.0, -2.0], [5.0, 3.0]])
    goal = np.array([100.0, 5.0])
    if kind == "flocking":
        prm = PRM.replace(**change)
        out = swarmfly.FlockingController(prm).command(np.zeros(3, int), p, v, goal_rel=[goal])
        r = ref.flocking_command(prm, p, v, np.zeros((3, 2, 2)), goal, False)
        u_psi = np.array([math.cos(out.psi[0]), math.sin(out.psi[0])])
        unclipped = prm.kp * out.r_d[0] + prm.kv * out.r_d_dot[0] + out.v_g[0] * u_psi
    else:
        prm = swarmfly.VasarhelyiParams(**change)
        own = np.array([1.0, 0.5])
        out = swarmfly.VasarhelyiController(prm).command(
            np.zeros(3, int), p, v, goal_rel=[goal], own_velocity=[own]
        )
        r = ref.vasarhelyi_command(prm, p, v, goal, own, False)
        u_psi = np.array([math.cos(out.psi[0]), math.sin(out.psi[0])])
        unclipped = out.v_g[0] * u_psi + out.r_d[0] + out.r_d_dot[0]
    v_d = out.v_d[0]
    assert out.speed_limited[0]
    np.testing.assert_allclose(np.hypot(*v_d), prm.v_max, rtol=1e-12)
    np.testing.assert_allclose(r.v_d, v_d, rtol=1e-12)
    if not out.safety_active[0]:  # else the separation terms are not among the outputs
        np.testing.assert_allclose(v_d, prm.v_max * unclipped / np.hypot(*unclipped), rtol=1e-9)


def test_a_huge_separation_term_points_the_command_away_and_cancels_symmetrically():
    # safety_gain * p overflowed to inf before its division by d: one UAV 1e149 m ahead
    # within a 1e150 m safety distance gave NaN (inf / inf), two on opposite sides NaN too
    # (inf - inf). The unit vector is taken first.
    prm = PRM.replace(safety_distance=1e150, safety_gain=1e10)
    ctl = swarmfly.FlockingController(prm)
    goal = np.array([100.0, 5.0])
    one = ctl.command([0], [[1e149, 0.0]], goal_rel=[goal])
    np.testing.assert_allclose(one.v_d[0], [-prm.v_max, 0.0], rtol=0, atol=1e-12)
    p2 = np.array([[1e149, 0.0], [-1e149, 0.0]])
    two = ctl.command([0, 0], p2, goal_rel=[goal])
    assert np.all(np.isfinite(two.v_d)) and np.hypot(*two.v_d[0]) <= prm.v_max * (1 + 1e-12)
    for p, out in ((p2[:1], one), (p2, two)):
        r = ref.flocking_command(prm, p, np.zeros_like(p), np.zeros((len(p), 2, 2)), goal, False)
        np.testing.assert_allclose(r.v_d, out.v_d[0], rtol=1e-12, atol=1e-12)


def test_a_rear_ratio_below_the_machine_epsilon_is_refused_naming_it():
    # 1 - (1 - 1e-17) rounds to 0: the weight straight behind had been 0, refused later as a
    # "weight_function" value, a field the user never set.
    for r in (1e-17, 1e-300):
        with pytest.raises(ValueError, match=r"^weight_rear_ratio: must be >= 2\.22"):
            swarmfly.FlockingParams(weight_form="linear", weight_rear_ratio=r)
    core = swarmfly.FlockingParams().to_core()
    core.weight_rear_ratio = 1e-17
    with pytest.raises(ValueError, match=r"^weight_rear_ratio: must be >= 2\.22"):
        core.validate()
    prm = swarmfly.FlockingParams(weight_form="linear", weight_rear_ratio=2.220446049250313e-16)
    w = swarmfly.neighbour_weights(prm, [0.0, math.pi], 0.0)
    assert w[1] > 0.0 and abs(w.sum() - 1.0) < 1e-15


def test_bad_inputs() -> None:
    p = np.array([[10.0, 0.0], [0.0, 12.0]])
    g = np.array([[50.0, 0.0]])
    z = np.zeros(2, int)
    with pytest.raises(ValueError, match="obs_p"):
        CTL.command(z, [[np.nan, 0.0], [1.0, 2.0]], goal_rel=g)
    with pytest.raises(ValueError, match="obs_p"):
        CTL.command(z, np.zeros((2, 3)), goal_rel=g)
    with pytest.raises(ValueError, match="obs_v"):
        CTL.command(z, p, np.zeros((3, 2)), goal_rel=g)
    with pytest.raises(ValueError, match="obs_v"):
        CTL.command(z, p, [[0.0, np.inf], [0.0, 0.0]], goal_rel=g)
    with pytest.raises(ValueError, match="obs_cov"):
        CTL.command(z, p, None, np.array([[[1.0, 0.0], [0.0, -1.0]]] * 2), goal_rel=g)
    with pytest.raises(ValueError, match="obs_cov"):
        CTL.command(z, p, None, np.array([[[1.0, 0.5], [0.0, 1.0]]] * 2), goal_rel=g)
    with pytest.raises(ValueError, match="obs_agent"):
        CTL.command([0, 1], p, goal_rel=g)
    with pytest.raises(ValueError, match="obs_agent"):
        CTL.command([0], p, goal_rel=g)
    with pytest.raises(ValueError, match="goal_rel"):
        CTL.command(z, p, goal_rel=[[np.nan, 0.0]])
    with pytest.raises(ValueError, match="goal_rel"):
        CTL.command(z, p, goal_rel=[50.0, 0.0])
    # Finite but beyond what a squared norm carries (> ~1.3e154): the law's goal term used to
    # vanish silently (a goal 1e155 m ahead gave a command away from it).
    with pytest.raises(ValueError, match=r"goal_rel: must be finite and at most 1e150"):
        CTL.command(z, p, goal_rel=[[1e155, 0.0]])
    with pytest.raises(ValueError, match=r"^obs\[1\]\.v: must be finite and at most 1e150"):
        CTL.command(z, p, [[0.0, 0.0], [1e200, 0.0]], goal_rel=g)
    with pytest.raises(ValueError, match=r"v_new: must be finite and at most 1e150"):
        CTL.limit_acceleration(np.zeros((1, 2)), np.full((1, 2), 1e160), 0.1)
    with pytest.raises(ValueError, match="goal_is_target"):
        CTL.command(z, p, goal_rel=g, goal_is_target=[True, False])
    with pytest.raises(ValueError, match="goal_is_target"):
        CTL.command(z, p, goal_rel=g, goal_is_target=1)
    with pytest.raises(ValueError, match="dt"):
        CTL.limit_acceleration(np.zeros((1, 2)), np.ones((1, 2)), -0.1)
    with pytest.raises(ValueError, match="own_velocity"):
        swarmfly.VasarhelyiController().command(z, p, goal_rel=g, own_velocity=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="phi"):
        swarmfly.neighbour_weights(PRM, [np.nan], 0.0)


# --- closed loop ---------------------------------------------------------------------------------


def random_start(rng: np.random.Generator, n: int, radius: float = 20.0, min_sep: float = 8.0):
    pts: list[np.ndarray] = []
    while len(pts) < n:
        q = rng.uniform(-radius, radius, 2)
        if np.linalg.norm(q) <= radius and all(np.linalg.norm(q - s) >= min_sep for s in pts):
            pts.append(q)
    return np.array(pts)


def gabriel_pairs(x: np.ndarray) -> np.ndarray:
    """Distances of the Gabriel-graph pairs of the true positions (the 'neighbour' pairs):
    i-j is a pair when no third UAV lies inside the disc with diameter i-j."""
    n = len(x)
    i, j = np.triu_indices(n, 1)
    c = (x[i] + x[j]) / 2
    r2 = np.sum((x[i] - x[j]) ** 2, axis=1) / 4
    inside = np.sum((x[None, :, :] - c[:, None, :]) ** 2, axis=2) < r2[:, None] * (1 - 1e-12)
    inside[np.arange(len(i)), i] = inside[np.arange(len(i)), j] = False
    return np.sqrt(4 * r2[~inside.any(axis=1)])


def fly(
    ctl,
    seed: int,
    v_D: float = 5.0,
    dist: float = 200.0,
    n: int = 6,
    baseline: bool = False,
    start_radius: float = 20.0,
):
    """Perfect sensing, first-order velocity response (tau) with the acceleration limit, 10 Hz.

    The goal lies dist + d_max ahead of the start centroid; the run ends when the centroid
    has covered `dist`. Returns mean CVR (eq:cvr), mean/std neighbour distance over the second
    half, and the smallest pair distance over the whole run.
    """
    rng = np.random.default_rng(seed)
    dt, tau, a_max = 0.1, 0.3, 3.0
    x = random_start(rng, n, start_radius)
    v = np.zeros((n, 2))
    v_cmd = np.zeros((n, 2))
    c0 = x.mean(0)
    goal = c0 + np.array([dist + PRM.d_max, 0.0]) @ np.array(
        [[np.cos(a := rng.uniform(-np.pi, np.pi)), np.sin(a)], [-np.sin(a), np.cos(a)]]
    )
    ii, jj = np.where(~np.eye(n, dtype=bool))
    cvr, dn, dmin, t, c_prev, blind, turned, safety = [], [], np.inf, 0.0, c0, [], [], False
    half_blind = math.radians((360.0 - PRM.fov_deg) / 2)
    while np.linalg.norm(x.mean(0) - c0) < dist and t < 3 * dist / v_D:
        rel, relv = x[jj] - x[ii], v[jj] - v[ii]
        if baseline:
            out = ctl.command(ii, rel, relv, goal_rel=goal - x, own_velocity=v)
        else:
            out = ctl.command(ii, rel, relv, goal_rel=goal - x)
        step = out.v_d - v_cmd
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        v_cmd = v_cmd + step * np.minimum(1.0, a_max * dt / np.maximum(norm, 1e-12))
        v = v + (1.0 - np.exp(-dt / tau)) * (v_cmd - v)
        x = x + v * dt
        t += dt
        c = x.mean(0)
        cvr.append(np.linalg.norm(c - c_prev) / dt / v_D)
        c_prev = c
        dn.append(gabriel_pairs(x))
        # a UAV within 30 m inside the 40 deg blind spot of the commanded heading
        near = np.linalg.norm(rel, axis=1) <= 30.0
        behind = np.abs(
            np.angle(np.exp(1j * (np.arctan2(rel[:, 1], rel[:, 0]) - out.heading[ii] - np.pi)))
        )
        blind.append(np.bincount(ii, weights=near & (behind < half_blind), minlength=n) > 0)
        turned.append(np.abs(np.angle(np.exp(1j * (out.heading - out.psi)))) > 1e-6)
        safety = safety or bool(out.safety_active.any())
        dmin = min(dmin, np.linalg.norm(x[:, None] - x[None], axis=2)[np.triu_indices(n, 1)].min())
    second = np.concatenate(dn[len(dn) // 2 :])
    return {
        "t": t,
        "cvr": float(np.mean(cvr)),
        "d_mean": float(second.mean()),
        "d_std": float(second.std()),
        "d_min": float(dmin),
        "blind": float(np.mean(blind)),
        "turned": float(np.mean(turned)),
        "safety": safety,
    }


def test_closed_loop_six_uavs_200m() -> None:
    rows = []
    for seed in range(3):
        r = fly(swarmfly.FlockingController(PRM), seed)
        rows.append(("paper", seed, r))
        assert abs(r["d_mean"] - PRM.d_des) <= 0.1 * PRM.d_des, r
        assert r["cvr"] >= 0.9, r
        assert r["d_min"] >= SAFETY_DISTANCE, r
        assert r["blind"] == 0.0, r  # the heading command kept every UAV in view
        assert not r["safety"], r  # the figures are the paper's law alone (no emergency push)
    # The baseline, not asserted: published parameters (r0_rep = 25 m), and with its repulsion
    # range set to d_des so that both aim at the same spacing.
    for name, vp in [
        ("vasarhelyi", swarmfly.VasarhelyiParams(v_flock=PRM.v_D)),
        ("vas r0=d_des", swarmfly.VasarhelyiParams(v_flock=PRM.v_D, r0_rep=PRM.d_des)),
    ]:
        for seed in range(3):
            rows.append((name, seed, fly(swarmfly.VasarhelyiController(vp), seed, baseline=True)))
    print("\ncontroller   seed  time[s]  CVR    d_n[m]  sd[m]  d_min[m]  blind  turned")
    for name, seed, r in rows:
        print(
            f"{name:<12} {seed:>4}  {r['t']:7.1f}  {r['cvr']:.3f}  {r['d_mean']:6.2f}  "
            f"{r['d_std']:5.2f}  {r['d_min']:6.2f}  {r['blind']:.3f}  {r['turned']:.3f}"
        )


def test_closed_loop_follows_and_stops_at_target() -> None:
    """Interception (the paper's Fig. 7 task): 5 UAVs follow a target UAV moving at 3.2 m/s for
    40 s, then it stops. Nobody closes on it inside the safety band, the swarm keeps up, and
    it comes to rest around d_min."""
    for seed in range(2):
        rng = np.random.default_rng(seed)
        n, dt, tau, a_max = 5, 0.1, 0.3, 3.0
        x = random_start(rng, n)
        v = np.zeros((n, 2))
        v_cmd = np.zeros((n, 2))
        target, target_v = np.array([60.0, 0.0]), np.array([3.0, 1.0])
        ii, jj = np.where(~np.eye(n, dtype=bool))
        d_target, d_pair, lag = np.inf, np.inf, 0.0
        for k in range(800):
            if k == 400:
                target_v = np.zeros(2)
            out = CTL.command(
                ii, x[jj] - x[ii], v[jj] - v[ii], goal_rel=target - x, goal_is_target=True
            )
            step = out.v_d - v_cmd
            norm = np.linalg.norm(step, axis=1, keepdims=True)
            v_cmd = v_cmd + step * np.minimum(1.0, a_max * dt / np.maximum(norm, 1e-12))
            v = v + (1.0 - np.exp(-dt / tau)) * (v_cmd - v)
            x = x + v * dt
            target = target + target_v * dt
            d_target = min(d_target, np.linalg.norm(x - target, axis=1).min())
            d_pair = min(
                d_pair, np.linalg.norm(x[:, None] - x[None], axis=2)[np.triu_indices(n, 1)].min()
            )
            if k > 200:
                lag = max(lag, np.linalg.norm(x.mean(0) - target))
        rest = np.linalg.norm(x - target, axis=1)
        print(
            f"\ninterception seed {seed}: closest to target {d_target:.2f} m, closest pair "
            f"{d_pair:.2f} m, max centroid lag {lag:.2f} m, at rest {rest.min():.1f}-{rest.max():.1f} m"
        )
        assert d_target >= 0.8 * PRM.d_min, d_target
        assert d_pair >= SAFETY_DISTANCE, d_pair
        assert lag <= PRM.d_max + PRM.d_des, lag  # cohesive and keeping up
        assert np.linalg.norm(v, axis=1).max() < 0.5  # at rest around the stopped target


def main() -> None:
    """Gain sweep of the closed loop (perfect sensing), printed: `python tests/python/test_control.py`."""
    print("kp   kv   CVR    d_n[m]  sd[m]  d_min[m]   (mean of seeds 0-2)")
    for kp in (0.2, 0.4, 0.8):
        for kv in (0.0, 0.5, 1.0):
            rs = [fly(swarmfly.FlockingController(PRM.replace(kp=kp, kv=kv)), s) for s in range(3)]
            m = {k: float(np.mean([r[k] for r in rs])) for k in rs[0]}
            print(
                f"{kp:.1f}  {kv:.1f}  {m['cvr']:.3f}  {m['d_mean']:6.2f}  {m['d_std']:5.2f}  "
                f"{m['d_min']:6.2f}"
            )
    print("20 UAVs (start disc 40 m): closest pair [m] with / without the emergency separation")
    for seed in range(2):
        on = fly(swarmfly.FlockingController(PRM), seed, n=20, start_radius=40.0)
        off = fly(
            swarmfly.FlockingController(PRM.replace(safety_distance=0.0)),
            seed,
            n=20,
            start_radius=40.0,
        )
        print(f"seed {seed}: {on['d_min']:.2f} / {off['d_min']:.2f}  (CVR {on['cvr']:.3f})")


if __name__ == "__main__":
    main()


def test_integer_params_beyond_the_core_int_raise_naming_the_range() -> None:
    """k_neighbours=2**40 was accepted by FlockingParams and only failed in to_core with a
    raw pybind11 TypeError; the core's field is an int, so [1, 2**31 - 1] is checked here."""
    with pytest.raises(ValueError, match=r"^k_neighbours: must be an integer in \[1, 2147483647\]"):
        swarmfly.FlockingParams(k_neighbours=2**40)
    with pytest.raises(ValueError, match=r"^k_neighbours: must be an integer"):
        swarmfly.FlockingParams(k_neighbours=True)
    assert swarmfly.FlockingParams(k_neighbours=2**31 - 1).to_core().k_neighbours == 2**31 - 1
    assert swarmfly.FlockingParams(k_neighbours=np.int64(4)).k_neighbours == 4


def test_rollout_steps_are_bounded_by_the_core_int_and_by_memory(monkeypatch) -> None:
    """rollout(steps=10**12) reached pybind11 (TypeError); steps that fit an int but whose
    recorded positions cannot fit in memory must raise before anything is allocated."""
    c = swarmfly.VasarhelyiController()
    p0, v0, g = np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), np.full((1, 2), 100.0)
    p0[0, 1, 0] = 10.0
    with pytest.raises(ValueError, match=r"^steps: must be an integer in \[0, 2147483647\]"):
        c.rollout(p0, v0, g, 10**12, record_every=10**12)
    with pytest.raises(ValueError, match=r"^record_every: must be an integer in \[1, 2147483647\]"):
        c.rollout(p0, v0, g, 10, record_every=2**40)
    # The memory bound is the machine's physical memory; pretend it is 1 MiB: 10**5 frames
    # of 1 x 2 x 2 doubles (3.2 MB) are refused, the same steps recorded every 100th pass.
    monkeypatch.setattr(swarmfly._validate, "_physical_memory", lambda: 2**20)
    with pytest.raises(ValueError, match=r"^steps: the recorded positions \(100001 frames"):
        c.rollout(p0, v0, g, 10**5)
    hist, _ = c.rollout(p0, v0, g, 10**3, record_every=100)
    assert hist.shape == (11, 1, 2, 2)


@pytest.mark.parametrize("field", ["p0", "v0", "goal"])
def test_rollout_bounds_positions_and_velocities_as_the_controller_does(field: str) -> None:
    """Beyond 1e150 a squared distance overflows to inf; command() refuses such inputs, the
    rollout used to fly them (agents at 1e200 m silently saw no one)."""
    c = swarmfly.VasarhelyiController()
    args = {"p0": np.zeros((1, 2, 2)), "v0": np.zeros((1, 2, 2)), "goal": np.full((1, 2), 100.0)}
    args["p0"][0, 1, 0] = 10.0
    args[field].flat[0] = 1e200
    with pytest.raises(ValueError, match=rf"^{field}: must be finite and at most 1e150"):
        c.rollout(steps=5, **args)


@pytest.mark.parametrize(
    "field,where",
    [
        ("obs_p", r"obs\[0\]\.p"),
        ("obs_v", r"obs\[0\]\.v"),
        ("goal_rel", "goal_rel"),
        ("own_velocity", "own_velocity"),
    ],
)
def test_vasarhelyi_command_bounds_its_inputs_as_the_flocking_law_does(field: str, where: str):
    """Beyond 1e150 a squared norm overflows: a neighbour's velocity of 1e160 gave a NaN
    command, a goal 1e300 m away a zero one (no motion toward it)."""
    args = {
        "obs_agent": [0],
        "obs_p": np.array([[13.0, 0.0]]),
        "obs_v": np.array([[1.0, 0.0]]),
        "goal_rel": np.array([[100.0, 0.0]]),
        "own_velocity": np.zeros((1, 2)),
    }
    ok = swarmfly.VasarhelyiController().command(**args).v_d
    assert np.isfinite(ok).all() and ok[0, 0] > 0.0  # toward the goal, the values in range
    args[field] = args[field].copy()
    args[field].flat[0] = 1e160
    with pytest.raises(ValueError, match=rf"^{where}: must be finite and at most 1e150"):
        swarmfly.VasarhelyiController().command(**args)
