"""Pure-NumPy reference of the flocking controller and the Vásárhelyi baseline.

Same behaviour as :class:`swarmfly.FlockingController` and :class:`swarmfly.VasarhelyiController`
(C++), written for one focal UAV in the paper's notation (eq:control, eq:position_error,
eq:weight, eq:vg). Inputs are relative to the focal UAV: ``p`` (m, 2) positions, ``v`` (m, 2)
velocities, ``cov`` (m, 2, 2) position covariances, ``goal`` (2,) goal minus self.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..control import FlockingParams, VasarhelyiParams

Array = NDArray[np.float64]
TINY = 1e-9
#: Longest base of the triangle rule over d_des: 2 sin(75 deg), an apex angle of 150 deg (the
#: C++ kTriangleMaxBaseRatio; beyond it the apex velocity grows without bound).
TRIANGLE_MAX_BASE_RATIO = 1.9318516525781366
#: Angles within this of an angular threshold (separation, triangle) count on its inclusive
#: side [rad], as in the C++ law: exact lattices put bearings exactly on 60 / 90 / 120 deg.
ANGLE_TIE = 1e-9


def wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    r = float(np.remainder(a + np.pi, 2 * np.pi) - np.pi)
    return np.pi if r <= -np.pi else r


def bearing(p: Array) -> float:
    return float(np.arctan2(p[1], p[0]))


def v_group(prm: FlockingParams, r: float) -> float:
    """|v_G| of eq:vg."""
    if r <= prm.d_min:
        return 0.0
    if r > prm.d_max:
        return prm.v_D
    return prm.v_D * (r - prm.d_min) / (prm.d_max - prm.d_min)


def raw_weight(prm: FlockingParams, theta: float) -> float:
    if prm.weight_form == "von_mises":
        return float(np.exp(prm.weight_kappa * (np.cos(theta) - 1.0)))
    return 1.0 - (1.0 - prm.weight_rear_ratio) * theta / np.pi


def weights(prm: FlockingParams, phi: Array, psi: float) -> Array:
    """w(phi_i, Psi) of eq:weight: raw weights of theta_i = |phi_i - Psi|, normalised."""
    raw = np.array([raw_weight(prm, abs(wrap(ph - psi))) for ph in phi])
    return raw / raw.sum() if raw.size else raw


def select(prm: FlockingParams, p: Array, cov: Array) -> list[int]:
    """N from O: trusted, in range, not behind another candidate (Gabriel), k nearest with a
    minimum angular separation."""
    cand = []
    for i in range(len(p)):
        d = np.linalg.norm(p[i])
        sigma = np.sqrt(max(0.0, np.linalg.eigvalsh(0.5 * (cov[i] + cov[i].T)).max()))
        if TINY < d <= prm.perception_radius and sigma <= prm.max_position_sigma:
            cand.append(i)
    if prm.gabriel:
        cand = [
            j
            for j in cand
            if not any(k != j and p[k] @ (p[k] - p[j]) < -1e-9 * (p[j] @ p[j]) for k in cand)
        ]
    cand.sort(key=lambda j: np.linalg.norm(p[j]))  # stable: ties keep input order
    sel: list[int] = []
    g0 = 0
    while g0 < len(cand) and len(sel) < prm.k_neighbours:
        d0 = float(np.linalg.norm(p[cand[g0]]))
        g1 = g0
        while g1 < len(cand) and np.linalg.norm(p[cand[g1]]) - d0 <= 1e-9 * max(1.0, d0):
            g1 += 1
        taken = list(sel)  # a tie group is checked against nearer groups only, taken whole
        for j in cand[g0:g1]:
            if all(
                abs(wrap(bearing(p[s]) - bearing(p[j])))
                >= np.deg2rad(prm.min_angular_separation_deg) - ANGLE_TIE
                for s in taken
            ):
                sel.append(j)
        g0 = g1
    return sel


def g_distance(d_keep: float, p: Array, v: Array) -> tuple[Array, Array]:
    """Keep d_keep to one neighbour: g = (d - d_keep) u and its derivative for p' = v."""
    d = np.linalg.norm(p)
    u = p / d
    return (d - d_keep) * u, v - d_keep * (v - u * (u @ v)) / d


def g_triangle(
    d_des: float, pi: Array, vi: Array, pj: Array, vj: Array
) -> tuple[Array, Array] | None:
    """The point at d_des from both neighbours on the focal UAV's side of their base, for a
    base shorter than ``TRIANGLE_MAX_BASE_RATIO * d_des`` (apex angle below 150 deg)."""
    b = pj - pi
    L = np.linalg.norm(b)
    if not L > TINY or L >= TRIANGLE_MAX_BASE_RATIO * d_des:
        return None
    m = (pi + pj) / 2
    n0 = np.array([-b[1], b[0]]) / L
    h = np.sqrt(d_des**2 - L**2 / 4)
    s = 1.0 if -(m @ n0) >= 0 else -1.0
    q = m + s * h * n0
    bd = vj - vi
    Ld = (b @ bd) / L
    hd = -L * Ld / (4 * h)
    n0d = np.array([-bd[1], bd[0]]) / L - np.array([-b[1], b[0]]) * Ld / L**2
    return q, (vi + vj) / 2 + s * (hd * n0 + h * n0d)


def blind_spot_heading(
    preferred: float, bearings: list[float], fov_deg: float, margin_deg: float
) -> float:
    """Heading nearest ``preferred`` with every bearing clear of the rear blind spot."""
    half = np.deg2rad((360.0 - fov_deg) / 2 + margin_deg)
    pref = wrap(preferred)
    if not bearings or half <= 0:
        return pref

    def clearance(h: float) -> float:
        return min([np.pi] + [abs(wrap(b - h - np.pi)) for b in bearings])

    cands = [pref]
    for b in bearings:
        cands += [wrap(b + np.pi + half), wrap(b + np.pi - half)]
    rear = sorted(wrap(b) for b in bearings)
    for i, a in enumerate(rear):
        nxt = rear[i + 1] if i + 1 < len(rear) else rear[0] + 2 * np.pi
        cands.append(wrap((a + nxt) / 2 - np.pi))
    tol = 1e-9
    best, best_dev, best_clear, found = pref, 1e300, -1.0, False
    for h in cands:
        c = clearance(h)
        if c < half - tol:
            continue
        dev = abs(wrap(h - pref))
        if not found or dev < best_dev - tol or (abs(dev - best_dev) <= tol and c > best_clear):
            best, best_dev, best_clear, found = h, dev, c, True
    if found:
        return best
    for h in cands:
        c = clearance(h)
        dev = abs(wrap(h - pref))
        if c > best_clear + tol or (abs(c - best_clear) <= tol and dev < best_dev):
            best, best_dev, best_clear = h, dev, c
    return best


@dataclass
class Command:
    """One agent's result (the fields of :class:`swarmfly.ControlOutput` for one row)."""

    v_d: Array
    heading: float
    psi: float
    r_d: Array
    r_d_dot: Array
    v_g: float
    target_in_n: bool
    target_weight: float
    selected: list[int] = field(default_factory=list)
    weights: list[float] = field(default_factory=list)
    rules: list[int] = field(default_factory=list)


def flocking_command(
    prm: FlockingParams, p: Array, v: Array, cov: Array, goal: Array, goal_is_target: bool
) -> Command:
    """eq:control for one focal UAV."""
    sel = select(prm, p, cov)
    r_T = float(np.linalg.norm(goal))
    vg = v_group(prm, r_T)
    target_in = goal_is_target and TINY < r_T <= prm.d_min
    centroid = p[sel].mean(axis=0) if sel else np.zeros(2)
    to_goal = goal - centroid
    if np.linalg.norm(to_goal) <= TINY:
        to_goal = goal
    psi = bearing(to_goal) if np.linalg.norm(to_goal) > TINY else 0.0
    phi = np.array([bearing(p[j]) for j in sel])
    w_all = weights(prm, np.append(phi, bearing(goal)) if target_in else phi, psi)
    w = w_all[: len(sel)]
    order = sorted(range(len(sel)), key=lambda i: (phi[i], i))
    rank = {i: r for r, i in enumerate(order)}
    n = len(sel)
    r_d, r_d_dot, rules = np.zeros(2), np.zeros(2), []
    for i in range(n):
        pi, vi = p[sel[i]], v[sel[i]]
        apexes = []
        if n >= 2:
            partners = {order[(rank[i] - 1) % n], order[(rank[i] + 1) % n]}
            for j in sorted(partners, key=lambda j: (rank[j] - rank[i]) % n):
                if abs(wrap(phi[j] - phi[i])) > np.deg2rad(prm.triangle_angle_deg) + ANGLE_TIE:
                    continue
                tri = g_triangle(prm.d_des, pi, vi, p[sel[j]], v[sel[j]])
                if tri is not None:
                    apexes.append(tri)
        if apexes:
            g = np.mean([a[0] for a in apexes], axis=0)
            gd = np.mean([a[1] for a in apexes], axis=0)
            rules.append(1)
        else:
            g, gd = g_distance(prm.d_des, pi, vi)
            rules.append(0)
        r_d = r_d + w[i] * g
        r_d_dot = r_d_dot + w[i] * gd
    tw = 0.0
    if target_in:
        tw = float(w_all[-1])
        r_d = r_d + tw * (r_T - prm.d_min) * goal / r_T
    v_d = prm.kp * r_d + prm.kv * r_d_dot + vg * np.array([np.cos(psi), np.sin(psi)])
    for q in p:  # emergency separation (not in the paper)
        d = np.linalg.norm(q)
        if TINY < d < prm.safety_distance:
            push = prm.safety_gain * (prm.safety_distance - d)
            with np.errstate(over="ignore"):
                term = push * q / d
            if not np.all(np.isfinite(term)):  # push * q overflowed: the unit vector first
                term = push * (q / d)
            v_d = v_d - term
    if target_in:
        u = goal / r_T
        v_d = v_d - max(0.0, v_d @ u) * u
    v_d = clip_speed(v_d, prm.v_max)
    bearings = [bearing(q) for q in p if TINY < np.linalg.norm(q) <= prm.heading_radius]
    if goal_is_target and TINY < r_T <= prm.heading_radius:
        bearings.append(bearing(goal))
    heading = blind_spot_heading(psi, bearings, prm.fov_deg, prm.blind_margin_deg)
    return Command(v_d, heading, psi, r_d, r_d_dot, vg, target_in, tw, sel, list(w), rules)


def clip_speed(v: Array, v_max: float) -> Array:
    """``v`` scaled to length ``v_max`` when longer; a ``v`` whose squared norm overflows is
    measured after dividing by its larger component (the core's clip_speed)."""
    with np.errstate(over="ignore"):
        speed = float(np.sqrt(v @ v))
    if not speed > v_max:
        return v
    if math.isfinite(speed):
        return v * (v_max / speed)
    u = v / np.max(np.abs(v))
    return u * (v_max / float(np.sqrt(u @ u)))


def braking(r: float, a: float, p: float) -> float:
    """D(r, a, p) of Vásárhelyi et al. 2018."""
    if r <= 0:
        return 0.0
    if r * p < a / p:
        return r * p
    return float(np.sqrt(2 * a * r - a**2 / p**2))


def vasarhelyi_command(
    prm: VasarhelyiParams, p: Array, v: Array, goal: Array, own_v: Array, goal_is_target: bool
) -> Command:
    """Repulsion + alignment (friction) + goal-directed self-propulsion for one focal UAV."""
    v_rep, v_fr, sel, bearings = np.zeros(2), np.zeros(2), [], []
    for i in range(len(p)):
        d = np.linalg.norm(p[i])
        if not TINY < d <= prm.interaction_radius:
            continue
        sel.append(i)
        bearings.append(bearing(p[i]))
        if d < prm.r0_rep:
            v_rep += prm.p_rep * (prm.r0_rep - d) * (-p[i] / d)
        v_ij = np.linalg.norm(v[i])
        allowed = max(prm.v_frict, braking(d - prm.r0_frict, prm.a_frict, prm.p_frict))
        if v_ij > allowed:
            v_fr += prm.C_frict * (v_ij - allowed) * v[i] / v_ij
    r_T = float(np.linalg.norm(goal))
    if goal_is_target and r_T > TINY:
        if r_T < prm.r0_rep:
            v_rep += prm.p_rep * (prm.r0_rep - r_T) * (-goal / r_T)
        if r_T <= prm.interaction_radius:
            bearings.append(bearing(goal))
    direction = np.zeros(2)
    if np.linalg.norm(own_v) > TINY:
        direction += (1 - prm.goal_weight) * own_v / np.linalg.norm(own_v)
    if r_T > TINY:
        direction += prm.goal_weight * goal / r_T
    if np.linalg.norm(direction) <= TINY:
        direction = goal / r_T if r_T > TINY else np.array([1.0, 0.0])
    direction = direction / np.linalg.norm(direction)
    speed = prm.v_flock
    if r_T > TINY or prm.goal_weight > 0:
        if r_T <= prm.d_min:
            speed = 0.0
        elif r_T <= prm.d_max:
            speed = prm.v_flock * (r_T - prm.d_min) / (prm.d_max - prm.d_min)
    v_d = speed * direction + v_rep + v_fr
    v_d = clip_speed(v_d, prm.v_max)
    psi = bearing(direction)
    heading = blind_spot_heading(psi, bearings, prm.fov_deg, prm.blind_margin_deg)
    tin = goal_is_target and TINY < r_T < prm.r0_rep
    return Command(v_d, heading, psi, v_rep, v_fr, speed, tin, 0.0, sel)
