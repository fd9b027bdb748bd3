"""The paper's flocking controller and the Vásárhelyi et al. 2018 reactive baseline.

:class:`FlockingController` evaluates the high-level law of Horyna et al. 2024,

    v_d = -kp e_p - kv e_v + v_G,  e_p = -r_d,  e_v = -d/dt r_d           (eq:control)
    r_d = sum_i w(phi_i, Psi) g(phi_i, d_i)                               (eq:position_error)
    sum_i w = 1, w falls strictly with theta_i = |phi_i - Psi|            (eq:weight)
    |v_G| = 0 / linear / v_D for ||r_T|| <= d_min / between / > d_max     (eq:vg)

on the neighbourhood N selected from the observable UAVs O, and returns a heading that keeps
the tracked UAVs out of the rear blind spot of the mutual-perception sensor.
:class:`VasarhelyiController` is the reactive flocking model the paper argues against, behind
the same call. Both evaluate many agents in one call (C++, GIL released).

The batched call
----------------
All inputs are relative to each focal agent (neighbour minus self, axes of its frame L).
Observations are a flat list of ``m`` rows, each belonging to one focal agent:

===================  ===========  ====================================================
``obs_agent``        (m,) int     focal agent of the row, in ``[0, n)``
``obs_p``            (m, 2)       relative position of the observed UAV [m]
``obs_v``            (m, 2)       relative velocity [m/s] (default zeros)
``obs_cov``          (m, 2, 2)    position covariance [m^2] (default zeros = exact)
``obs_id``           (m,) int     id of the observed UAV (default the row index)
``goal_rel``         (n, 2)       goal or target minus self [m]; ``n`` = number of agents
``goal_is_target``   (n,) bool    the goal is a target UAV (joins N inside d_min)
===================  ===========  ====================================================

The result is a :class:`ControlOutput` of per-agent arrays ``(n, ...)`` and per-row arrays
``(m,)`` (whether the row was selected into N, its weight and geometric rule).

Examples
--------
>>> import numpy as np, swarmfly
>>> ctl = swarmfly.FlockingController(swarmfly.FlockingParams())
>>> out = ctl.command(obs_agent=[], obs_p=np.zeros((0, 2)), goal_rel=[[100.0, 0.0]])
>>> out.v_d.round(6).tolist()  # empty neighbourhood: pure v_G toward the goal
[[5.0, 0.0]]
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._validate import (
    INT32_MAX,
    MAGNITUDE_MAX,
    BuiltFromParams,
    as_array,
    as_int_array,
    as_psd_covariances,
    check_allocation,
    check_bool,
    check_int,
    check_period,
    check_scalar,
)

#: Smallest ``a`` and ``p`` of the braking curve (``VasarhelyiParams.a_frict``, ``p_frict``):
#: it squares both, and a square below 1e-300 underflows (0 / 0 had been NaN).
BRAKING_MIN = 1e-150
_BRAKING_WHY = "the braking curve squares it"

#: The machine epsilon, the smallest ``weight_rear_ratio``.
EPSILON = float(np.finfo(float).eps)

__all__ = [
    "ControlOutput",
    "FlockingController",
    "FlockingParams",
    "VasarhelyiController",
    "VasarhelyiParams",
    "blind_spot_heading",
    "braking_curve",
    "group_speed",
    "limit_acceleration",
    "neighbour_weights",
    "select_neighbours",
]

_WEIGHT_FORMS = {"von_mises": 0, "linear": 1}
#: FlockingParams fields bounded by MAGNITUDE_MAX (as the core's FlockingParams::validate).
_BOUNDED_FIELDS = (
    "d_des",
    "v_D",
    "kp",
    "kv",
    "d_min",
    "d_max",
    "perception_radius",
    "max_position_sigma",
    "safety_distance",
    "safety_gain",
    "v_max",
    "a_max",
    "heading_radius",
)


@dataclass
class FlockingParams:
    """Parameters of the paper's flocking law (defaults and reasons: docs/model.md).

    Parameters
    ----------
    d_des : float
        Desired distance to a neighbour and leg of the triangle sub-formation [m] (paper: 13).
    v_D : float
        Desired maximal group speed of eq:vg [m/s] (paper: 5), at most ``v_max``.
    kp, kv : float
        Position gain [1/s] and velocity gain [-] of eq:control, >= 0.
    d_min, d_max : float
        eq:vg: v_G = 0 within ``d_min`` of the goal, v_D beyond ``d_max``, linear between;
        ``0 <= d_min < d_max``. A target joins N inside ``d_min``.
    k_neighbours : int
        At most this many UAVs form N (6: the valence of a triangular lattice); an integer
        in [1, 2**31 - 1], the range of the core's ``int``.
    perception_radius : float
        Observations farther than this are not candidates for N [m].
    min_angular_separation_deg : float
        A candidate within this angle of a nearer selected neighbour is skipped [deg].
    max_position_sigma : float
        Tracks whose largest position standard deviation exceeds this are ignored [m].
    gabriel : bool
        Drop a candidate j when another candidate lies inside the disc with diameter
        self..j (the Gabriel-graph rule: j is "behind" that UAV).
    triangle_angle_deg : float
        Two bearing-adjacent neighbours form a triangle sub-formation when the angle between
        their bearings is at most this [deg]; otherwise the distance rule applies.
    weight_form : {"von_mises", "linear"}
        Raw weight ``exp(kappa (cos theta - 1))`` or ``1 - (1 - rear_ratio) theta / pi``,
        normalised to sum 1 (eq:weight).
    weight_kappa : float
        Concentration of the von Mises form, in (0, 300] (beyond, the weight straight
        behind, exp(-2 kappa), underflows to 0).
    weight_rear_ratio : float
        Raw weight at theta = pi of the linear form, in [2.2e-16 (the machine epsilon), 1).
    safety_distance : float
        Emergency separation (not in the paper): every tracked UAV closer than this adds
        ``safety_gain * (safety_distance - d)`` away from it [m]; 0 disables it. The default
        (0.5 d_des) lies below the distances of normal formation flight.
    safety_gain : float
        Gain of the emergency separation [1/s], >= 0.
    v_max : float
        Speed limit of v_d [m/s], at least ``v_D``.
    a_max : float
        Acceleration limit used by :meth:`FlockingController.limit_acceleration` [m/s^2].
    fov_deg : float
        Horizontal field of view of mutual perception (paper: 320; blind spot 360 - fov).
    blind_margin_deg : float
        Clearance kept on each side of the blind spot by the heading command [deg].
    heading_radius : float
        Tracked UAVs within this distance are kept out of the blind spot [m].
    """

    d_des: float = 13.0
    v_D: float = 5.0
    kp: float = 0.4
    kv: float = 0.5
    d_min: float = 13.0
    d_max: float = 33.0
    k_neighbours: int = 6
    perception_radius: float = 30.0
    min_angular_separation_deg: float = 15.0
    max_position_sigma: float = 4.0
    gabriel: bool = True
    triangle_angle_deg: float = 90.0
    weight_form: str = "von_mises"
    weight_kappa: float = 1.0
    weight_rear_ratio: float = 0.2
    safety_distance: float = 6.5
    safety_gain: float = 1.0
    v_max: float = 8.0
    a_max: float = 3.0
    fov_deg: float = 320.0
    blind_margin_deg: float = 5.0
    heading_radius: float = 30.0

    def __post_init__(self) -> None:
        self.d_des = check_scalar("d_des", self.d_des, positive=True)
        self.v_D = check_scalar("v_D", self.v_D, nonnegative=True)
        self.kp = check_scalar("kp", self.kp, nonnegative=True)
        self.kv = check_scalar("kv", self.kv, nonnegative=True)
        self.d_min = check_scalar("d_min", self.d_min, nonnegative=True)
        self.d_max = check_scalar("d_max", self.d_max, positive=True)
        if not self.d_min < self.d_max:
            raise ValueError(f"d_min: must be < d_max, got d_min={self.d_min}, d_max={self.d_max}")
        self.k_neighbours = check_int("k_neighbours", self.k_neighbours, 1, INT32_MAX)
        self.perception_radius = check_scalar(
            "perception_radius", self.perception_radius, positive=True
        )
        self.min_angular_separation_deg = check_scalar(
            "min_angular_separation_deg", self.min_angular_separation_deg, lo=0.0, hi=179.0
        )
        self.max_position_sigma = check_scalar(
            "max_position_sigma", self.max_position_sigma, positive=True
        )
        self.gabriel = check_bool("gabriel", self.gabriel)
        self.triangle_angle_deg = check_scalar(
            "triangle_angle_deg", self.triangle_angle_deg, lo=0.0, hi=180.0
        )
        if not isinstance(self.weight_form, str) or self.weight_form not in _WEIGHT_FORMS:
            raise ValueError(
                f"weight_form: must be one of {sorted(_WEIGHT_FORMS)}, got {self.weight_form!r}"
            )
        self.weight_kappa = check_scalar(  # exp(-2 kappa) underflows to 0 beyond ~372
            "weight_kappa",
            self.weight_kappa,
            positive=True,
            hi=300.0,
            why="the weight straight behind, exp(-2 kappa), would underflow to 0",
        )
        r = check_scalar("weight_rear_ratio", self.weight_rear_ratio, positive=True)
        if r < EPSILON:  # 1 - (1 - r) would round the weight straight behind to 0
            raise ValueError(
                f"weight_rear_ratio: must be >= {EPSILON!r} (the machine epsilon: below, "
                f"1 - (1 - r) rounds the weight straight behind to 0), got {r!r}"
            )
        if not r < 1.0:
            raise ValueError(f"weight_rear_ratio: must be < 1, got {r!r}")
        self.weight_rear_ratio = r
        self.safety_distance = check_scalar(
            "safety_distance", self.safety_distance, nonnegative=True
        )
        self.safety_gain = check_scalar("safety_gain", self.safety_gain, nonnegative=True)
        self.v_max = check_scalar("v_max", self.v_max, positive=True)
        if self.v_D > self.v_max:
            raise ValueError(
                f"v_D: must be <= v_max ({self.v_max}): the command is clipped to v_max, "
                f"got {self.v_D}"
            )
        self.a_max = check_scalar("a_max", self.a_max, positive=True)
        fov = check_scalar("fov_deg", self.fov_deg, positive=True, hi=360.0)
        self.fov_deg = fov
        self.blind_margin_deg = check_scalar(
            "blind_margin_deg", self.blind_margin_deg, nonnegative=True
        )
        self.heading_radius = check_scalar("heading_radius", self.heading_radius, nonnegative=True)
        # Lengths, speeds and gains within the inputs' bound: beyond it the law's products
        # overflow (d_des = 1e300 gave a NaN command).
        for name in _BOUNDED_FIELDS:
            check_scalar(
                name, getattr(self, name), hi=MAGNITUDE_MAX, why="the law's products would overflow"
            )

    def to_core(self) -> _core.FlockingParams:
        """The C++ options struct (validated once more on the C++ side)."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.FlockingParams()
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "weight_form":
                value = _WEIGHT_FORMS[value]
            setattr(p, f.name, value)
        p.validate()
        return p

    def replace(self, **changes: Any) -> FlockingParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass
class VasarhelyiParams:
    """Parameters of the Vásárhelyi et al. 2018 baseline (Science Robotics 3:eaat3536).

    The defaults of ``v_flock`` .. ``a_frict`` are the paper's optimised set (its Table 1,
    optimised at v_flock = 6 m/s, v_max = 8 m/s); the rest are ours (docs/model.md).

    Parameters
    ----------
    v_flock : float
        Self-propelled speed [m/s].
    v_max : float
        Speed cut-off of the total command [m/s].
    r0_rep, p_rep : float
        Repulsion range [m] and gain [1/s]: ``p_rep (r0_rep - r)`` away from closer agents.
    r0_frict, C_frict, v_frict, p_frict, a_frict : float
        Alignment: the velocity difference beyond ``max(v_frict, D(r - r0_frict, a_frict,
        p_frict))`` (braking curve D) is reduced with coefficient ``C_frict``.
    goal_weight : float
        Direction of self-propulsion: 0 = own velocity (published model), 1 = toward the goal.
    d_min, d_max : float
        Self-propulsion speed scheduled by the goal distance exactly like eq:vg.
    interaction_radius : float
        Agents farther than this are ignored [m].
    fov_deg, blind_margin_deg : float
        As in :class:`FlockingParams` (heading command).
    """

    v_flock: float = 6.0
    v_max: float = 8.0
    r0_rep: float = 25.0
    p_rep: float = 0.13
    r0_frict: float = 85.3
    C_frict: float = 0.05
    v_frict: float = 0.63
    p_frict: float = 3.2
    a_frict: float = 4.16
    goal_weight: float = 1.0
    d_min: float = 13.0
    d_max: float = 33.0
    interaction_radius: float = 30.0
    fov_deg: float = 320.0
    blind_margin_deg: float = 5.0

    def __post_init__(self) -> None:
        nonneg = ("v_flock", "p_rep", "C_frict", "v_frict", "d_min", "blind_margin_deg")
        pos = ("v_max", "r0_rep", "p_frict", "a_frict", "d_max", "interaction_radius")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            setattr(
                self,
                f.name,
                check_scalar(
                    f.name,
                    v,
                    nonnegative=f.name in nonneg,
                    positive=f.name in pos,
                    # as FlockingParams: beyond it the pair terms overflow (v_flock = 1e300
                    # gave a zero command)
                    lo=-MAGNITUDE_MAX,
                    hi=MAGNITUDE_MAX,
                    why="the law's products would overflow",
                ),
            )
        for name in ("a_frict", "p_frict"):  # the braking curve squares them
            check_scalar(name, getattr(self, name), lo=BRAKING_MIN, why=_BRAKING_WHY)
        check_scalar("goal_weight", self.goal_weight, lo=0.0, hi=1.0)
        check_scalar("fov_deg", self.fov_deg, positive=True, hi=360.0)
        if self.v_flock > self.v_max:  # as FlockingParams' v_D
            raise ValueError(
                f"v_flock: must be <= v_max ({self.v_max}): the command is clipped to v_max, "
                f"got {self.v_flock}"
            )
        if not self.d_min < self.d_max:
            raise ValueError(f"d_min: must be < d_max, got d_min={self.d_min}, d_max={self.d_max}")

    def to_core(self) -> _core.VasarhelyiParams:
        """The C++ options struct (validated once more on the C++ side)."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.VasarhelyiParams()
        for f in dataclasses.fields(self):
            setattr(p, f.name, getattr(self, f.name))
        p.validate()
        return p

    def replace(self, **changes: Any) -> VasarhelyiParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


class ControlOutput(NamedTuple):
    """Result of a batched controller call: ``n`` agents, ``m`` observation rows.

    Attributes
    ----------
    v_d : ndarray of float64
        (n, 2) desired velocity (eq:control), speed-limited [m/s]
    heading : ndarray of float64
        (n,) heading command [rad]
    psi : ndarray of float64
        (n,) group heading Psi [rad] (baseline: propulsion direction)
    r_d : ndarray of float64
        (n, 2) eq:position_error (baseline: sum of repulsion terms)
    r_d_dot : ndarray of float64
        (n, 2) d/dt r_d (baseline: sum of alignment terms)
    v_g : ndarray of float64
        (n,) |v_G| of eq:vg [m/s]
    target_in_n : ndarray of bool
        (n,) the target joined N (inside d_min)
    target_weight : ndarray of float64
        (n,) weight of the target in N (else 0)
    speed_limited : ndarray of bool
        (n,) the speed limit was active
    safety_active : ndarray of bool
        (n,) the emergency separation acted (baseline: never)
    n_selected : ndarray of int32
        (n,) |N|
    selected : ndarray of bool
        (m,) the row is in its agent's N
    weight : ndarray of float64
        (m,) weight w of the row (0 if not selected)
    rule : ndarray of int8
        (m,) 0 distance, 1 triangle, -1 not selected (or baseline)
    """

    v_d: NDArray[np.float64]
    heading: NDArray[np.float64]
    psi: NDArray[np.float64]
    r_d: NDArray[np.float64]
    r_d_dot: NDArray[np.float64]
    v_g: NDArray[np.float64]
    target_in_n: NDArray[np.bool_]
    target_weight: NDArray[np.float64]
    speed_limited: NDArray[np.bool_]
    safety_active: NDArray[np.bool_]
    n_selected: NDArray[np.int32]
    selected: NDArray[np.bool_]
    weight: NDArray[np.float64]
    rule: NDArray[np.int8]


def _batch_inputs(
    obs_agent: ArrayLike,
    obs_p: ArrayLike,
    obs_v: ArrayLike | None,
    obs_cov: ArrayLike | None,
    obs_id: ArrayLike | None,
    goal_rel: ArrayLike,
    goal_is_target: ArrayLike | bool,
) -> tuple[Any, ...]:
    goal = as_array("goal_rel", goal_rel, (None, 2))
    n = goal.shape[0]
    p = as_array("obs_p", obs_p, (None, 2))
    m = p.shape[0]
    agent = as_int_array("obs_agent", obs_agent, (m,))
    if m and (agent.min() < 0 or agent.max() >= n):
        raise ValueError(
            f"obs_agent: entries must lie in [0, {n}), got {agent.min()}..{agent.max()}"
        )
    v = np.zeros((m, 2)) if obs_v is None else as_array("obs_v", obs_v, (m, 2))
    cov = np.zeros((m, 2, 2)) if obs_cov is None else as_psd_covariances("obs_cov", obs_cov, m)
    ids = np.arange(m, dtype=np.int64) if obs_id is None else as_int_array("obs_id", obs_id, (m,))
    tgt = np.asarray(goal_is_target)
    if tgt.dtype != bool:
        raise ValueError(f"goal_is_target: must be bool, got dtype {tgt.dtype}")
    tgt = np.ascontiguousarray(np.broadcast_to(tgt, (n,))) if tgt.ndim == 0 else tgt
    if tgt.shape != (n,):
        raise ValueError(f"goal_is_target: must be a bool or have shape ({n},), got {tgt.shape}")
    return agent, ids, p, v, cov, goal, np.ascontiguousarray(tgt)


def _output(d: dict[str, Any]) -> ControlOutput:
    return ControlOutput(**{k: d[k] for k in ControlOutput._fields})


class FlockingController(BuiltFromParams[FlockingParams]):
    """The paper's flocking law (eq:control), evaluated for many agents at once.

    For each agent, ``v_d = -kp e_p - kv e_v + v_G`` with ``e_p = -r_d`` and
    ``e_v = -dr_d/dt`` (eq:control): ``r_d`` is the weighted sum of the geometric rules
    over the neighbourhood N (eq:position_error, weights of eq:weight, N chosen by
    :func:`select_neighbours`), and ``v_G`` has the magnitude of eq:vg along the group
    heading Psi (centroid of N -> goal). On top of the paper's law (docs/model.md): the
    emergency separation (``safety_distance``), the rule that no command closes on a
    target inside ``d_min``, the speed limit ``v_max`` and the blind-spot heading
    (:func:`blind_spot_heading`). The acceleration limit is a separate step,
    :meth:`limit_acceleration`.

    Parameters
    ----------
    params : FlockingParams, optional
        Defaults to ``FlockingParams()``.

    Raises
    ------
    ValueError
        ``params`` is not a :class:`FlockingParams` (message names ``params``), or one of
        its fields is invalid (message names the field).

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> ctl = swarmfly.FlockingController()
    >>> out = ctl.command(obs_agent=[0], obs_p=[[13.0, 0.0]], goal_rel=[[0.0, 100.0]])
    >>> out.selected.tolist(), out.rule.tolist()  # one neighbour at d_des: distance rule
    ([True], [0])
    >>> out.r_d.round(12).tolist()  # already at d_des from it: no position error
    [[0.0, 0.0]]
    """

    def __init__(self, params: FlockingParams | None = None) -> None:
        self._core = self._take_params(params, FlockingParams).to_core()

    def __repr__(self) -> str:
        return f"FlockingController({self._params!r})"

    def command(
        self,
        obs_agent: ArrayLike,
        obs_p: ArrayLike,
        obs_v: ArrayLike | None = None,
        obs_cov: ArrayLike | None = None,
        *,
        goal_rel: ArrayLike,
        goal_is_target: ArrayLike | bool = False,
        obs_id: ArrayLike | None = None,
    ) -> ControlOutput:
        """eq:control for every agent (see the module docstring for the array layout).

        Returns
        -------
        ControlOutput
            v_d is speed-limited (``v_max``) but not acceleration-limited; apply
            :meth:`limit_acceleration` with the previous command for that.
        """
        args = _batch_inputs(obs_agent, obs_p, obs_v, obs_cov, obs_id, goal_rel, goal_is_target)
        return _output(_core.flocking_batch(self._core, *args))

    __call__ = command

    def limit_acceleration(
        self, v_prev: ArrayLike, v_new: ArrayLike, dt: float
    ) -> NDArray[np.float64]:
        """Clamp ``v_new - v_prev`` (rows of (n, 2) arrays) to ``a_max * dt`` in norm.

        :func:`limit_acceleration` with this controller's params (see there).
        """
        return limit_acceleration(self._params, v_prev, v_new, dt)


class VasarhelyiController(BuiltFromParams[VasarhelyiParams]):
    """The Vásárhelyi et al. 2018 reactive flocking baseline behind the same batched call.

    Parameters
    ----------
    params : VasarhelyiParams, optional
        Defaults to ``VasarhelyiParams()`` (the published optimised set).
    """

    def __init__(self, params: VasarhelyiParams | None = None) -> None:
        self._core = self._take_params(params, VasarhelyiParams).to_core()

    def __repr__(self) -> str:
        return f"VasarhelyiController({self._params!r})"

    def command(
        self,
        obs_agent: ArrayLike,
        obs_p: ArrayLike,
        obs_v: ArrayLike | None = None,
        obs_cov: ArrayLike | None = None,
        *,
        goal_rel: ArrayLike,
        own_velocity: ArrayLike | None = None,
        goal_is_target: ArrayLike | bool = False,
        obs_id: ArrayLike | None = None,
    ) -> ControlOutput:
        """Repulsion + alignment + self-propulsion for every agent.

        ``own_velocity`` (n, 2) is each agent's velocity estimate (default zeros); it sets the
        direction of self-propulsion when ``goal_weight < 1``. ``obs_cov`` is accepted for
        interface parity and ignored.
        """
        agent, ids, p, v, cov, goal, tgt = _batch_inputs(
            obs_agent, obs_p, obs_v, obs_cov, obs_id, goal_rel, goal_is_target
        )
        n = goal.shape[0]
        own = (
            np.zeros((n, 2))
            if own_velocity is None
            else as_array("own_velocity", own_velocity, (n, 2))
        )
        return _output(_core.vasarhelyi_batch(self._core, agent, ids, p, v, cov, goal, tgt, own))

    __call__ = command

    def rollout(
        self,
        p0: ArrayLike,
        v0: ArrayLike,
        goal: ArrayLike,
        steps: int,
        dt: float = 0.1,
        tau: float = 0.5,
        record_every: int = 1,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Closed loop of the baseline with perfect sensing, entirely in C++ (GIL released).

        Every agent interacts with all agents within ``interaction_radius`` (a uniform grid
        finds them, so the cost grows with N, not N^2); the velocity follows the command
        with a first-order response of time constant ``tau``; positions integrate it.
        This is the loop that csviragh/robotsim simulates, used as a speed reference.

        Parameters
        ----------
        p0, v0 : array (B, N, 2)
            Initial positions [m] and velocities [m/s] of B worlds of N agents, finite
            and at most 1e150 in magnitude (as every position and velocity).
        goal : array (B, 2)
            Goal position of each world [m], bounded as ``p0``.
        steps : int
            Control periods to simulate, in [0, 2**31 - 1] (the core's ``int``). The
            recorded positions, ``(steps // record_every + 1) * B * N * 2`` doubles, must
            fit in the machine's physical memory, else ValueError before anything is
            allocated (raise ``record_every`` for long rollouts).
        dt, tau : float
            Control period and velocity time constant [s].
        record_every : int
            Keep every ``record_every``-th position, in [1, 2**31 - 1].

        Returns
        -------
        positions : array (steps // record_every + 1, B, N, 2)
        velocity : array (B, N, 2)
            Final velocities.
        """
        # bounded as the controller's inputs: beyond 1e150 a squared distance overflows
        p = as_array("p0", p0, (None, None, 2), magnitude=True)
        v = as_array("v0", v0, p.shape, magnitude=True)
        g = as_array("goal", goal, (p.shape[0], 2), magnitude=True)
        if p.shape[0] < 1 or p.shape[1] < 1:
            raise ValueError(f"p0: needs at least one world and one agent, got shape {p.shape}")
        n_steps = check_int("steps", steps, 0, INT32_MAX)
        every = check_int("record_every", record_every, 1, INT32_MAX)
        frames = n_steps // every + 1
        check_allocation(
            "steps",
            frames * p.shape[0] * p.shape[1] * 2 * 8,
            f"the recorded positions ({frames} frames of shape {p.shape})",
        )
        return _core.vasarhelyi_rollout(
            self._core,
            p,
            v,
            g,
            n_steps,
            check_period("dt", dt),  # dt = 1e300 had flown to 6e300 m with a zero velocity
            check_period("tau", tau),
            every,
        )


def _flocking(params: Any) -> FlockingParams:
    """``params`` of the module functions: a FlockingParams (None is not a default here)."""
    if not isinstance(params, FlockingParams):
        raise ValueError(f"params: must be a FlockingParams, got {type(params).__name__}")
    return params


def group_speed(params: FlockingParams, r: float) -> float:
    """|v_G| of eq:vg at distance ``r`` to the goal or target.

    eq:vg: ``|v_G| = 0`` for ``r <= d_min``, ``v_D`` for ``r > d_max`` and
    ``v_D (r - d_min) / (d_max - d_min)`` between (continuous at both ends); ``r`` is the
    paper's ``||r_T||``.

    Parameters
    ----------
    params : FlockingParams
        Supplies ``d_min``, ``d_max`` [m] and ``v_D`` [m/s].
    r : float
        Distance to the goal or target [m], finite and >= 0.

    Returns
    -------
    float
        The group speed [m/s], in ``[0, v_D]``.

    Raises
    ------
    ValueError
        ``params`` is not a :class:`FlockingParams` (names ``params``); ``r`` is negative
        or not finite (names ``r``).

    Examples
    --------
    >>> import swarmfly
    >>> p = swarmfly.FlockingParams()  # d_min = 13 m, d_max = 33 m, v_D = 5 m/s
    >>> swarmfly.group_speed(p, 10.0), swarmfly.group_speed(p, 23.0), swarmfly.group_speed(p, 50.0)
    (0.0, 2.5, 5.0)
    """
    core = _flocking(params).to_core()
    return float(_core.group_speed(core, check_scalar("r", r, nonnegative=True)))


def neighbour_weights(params: FlockingParams, phi: ArrayLike, psi: float) -> NDArray[np.float64]:
    """Weights of eq:weight for bearings ``phi`` (k,) and group heading ``psi`` [rad].

    The raw weight of ``theta_i = |wrap(phi_i - Psi)|`` in [0, pi] is
    ``exp(kappa (cos theta - 1))`` (``weight_form="von_mises"``) or
    ``1 - (1 - weight_rear_ratio) theta / pi`` (``"linear"``); the weights are normalised
    to sum 1, so they satisfy eq:weight: ``sum_i w = 1`` and ``w_i < w_j`` whenever
    ``theta_i > theta_j``. Angles are wrapped before the absolute value, so bearings on
    either side of the +-pi cut get the same theta.

    Parameters
    ----------
    params : FlockingParams
        Supplies ``weight_form``, ``weight_kappa`` and ``weight_rear_ratio``.
    phi : array_like (k,)
        Bearings of the neighbours in N [rad], finite (any real value; wrapped). ``k = 0``
        is allowed.
    psi : float
        Group heading Psi [rad], finite.

    Returns
    -------
    ndarray (k,)
        The weights w_i, positive and summing to 1 (empty for ``k = 0``).

    Raises
    ------
    ValueError
        ``params`` is not a :class:`FlockingParams` (names ``params``); ``phi`` is not
        1-D or not finite (names ``phi``); ``psi`` not finite (names ``psi``).

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> w = swarmfly.neighbour_weights(swarmfly.FlockingParams(), [0.0, np.pi], psi=0.0)
    >>> w.round(4).tolist()  # ahead vs straight behind: exp(0) : exp(-2), normalised
    [0.8808, 0.1192]
    """
    core = _flocking(params).to_core()
    ph = as_array("phi", phi, (None,))
    return np.asarray(_core.neighbour_weights(core, ph.tolist(), check_scalar("psi", psi)))


def select_neighbours(
    params: FlockingParams, obs_p: ArrayLike, obs_cov: ArrayLike | None = None
) -> NDArray[np.int64]:
    """Indices of N among the rows of one agent's observations ``obs_p`` (m, 2).

    The neighbourhood N of eq:position_error (the sum over ``i = 1..|N|``), taken from the
    observable UAVs O; the paper takes the rule from horyna2022sar without details, the one
    here is documented in docs/model.md ("Neighbour selection N from O"): drop rows whose
    largest position standard deviation ``sqrt(lambda_max(obs_cov))`` exceeds
    ``max_position_sigma``, that lie farther than ``perception_radius`` or at zero
    distance; with ``gabriel``, drop a row j when another candidate lies strictly inside
    the disc with diameter self..p_j; then walk the rest by increasing distance, skipping
    any within ``min_angular_separation_deg`` of one already taken, until
    ``k_neighbours`` are taken. Rows at equal distance (relative 1e-9) are judged and
    taken together, so N does not depend on the row order and ``|N|`` may exceed
    ``k_neighbours`` on such a tie.

    Parameters
    ----------
    params : FlockingParams
        Supplies the selection fields named above.
    obs_p : array_like (m, 2)
        Relative positions of the observed UAVs (neighbour minus self, axes of frame L)
        [m], finite, each coordinate at most 1e150 in magnitude. ``m = 0`` is allowed.
    obs_cov : array_like (m, 2, 2), optional
        Position covariances [m^2], finite, symmetric positive semi-definite. Default
        zeros (exactly known positions).

    Returns
    -------
    ndarray of int64 (|N|,)
        Row indices into ``obs_p``, sorted by increasing distance.

    Raises
    ------
    ValueError
        ``params`` is not a :class:`FlockingParams` (names ``params``); ``obs_p`` or
        ``obs_cov`` has the wrong shape or non-finite entries, or a covariance is not
        symmetric positive semi-definite (names the array, and the row); a position
        exceeds the magnitude bound (names the row, e.g. ``obs[1].p``).

    Examples
    --------
    >>> import swarmfly
    >>> obs = [[13.0, 0.0], [26.0, 0.0], [0.0, 13.0], [40.0, 0.0]]
    >>> swarmfly.select_neighbours(swarmfly.FlockingParams(), obs).tolist()
    [0, 2]

    Row 1 is behind row 0 (Gabriel rule), row 3 beyond the 30 m perception radius.
    """
    core = _flocking(params).to_core()
    p = as_array("obs_p", obs_p, (None, 2))
    m = p.shape[0]
    cov = np.zeros((m, 2, 2)) if obs_cov is None else as_psd_covariances("obs_cov", obs_cov, m)
    return np.asarray(_core.select_neighbours(core, p, np.zeros_like(p), cov), dtype=np.int64)


def blind_spot_heading(
    preferred: float, bearings: ArrayLike, fov_deg: float = 320.0, margin_deg: float = 5.0
) -> float:
    """Heading closest to ``preferred`` keeping every bearing out of the rear blind spot.

    Not an equation of the paper: it implements the heading control the paper describes
    against the ``360 - fov_deg`` blind spot of mutual perception (docs/model.md, "Limits
    and heading"). A heading h is admissible when every bearing lies at least
    ``half = (360 - fov_deg) / 2 + margin_deg`` [deg] away from ``h + pi`` (the direction
    straight behind). The result is the admissible heading nearest ``preferred`` (it is
    ``preferred`` itself or the edge of a forbidden interval ``bearing + pi +- half``); when
    no heading is admissible, the one that maximises the smallest clearance.

    Parameters
    ----------
    preferred : float
        Preferred heading [rad], finite (the controller passes the group heading Psi).
    bearings : array_like (k,)
        Bearings of the tracked UAVs to keep in view [rad], finite. ``k = 0`` is allowed.
    fov_deg : float
        Horizontal field of view [deg], in (0, 360] (paper: 320, a 40 deg blind spot).
    margin_deg : float
        Clearance kept on each side of the blind spot [deg], finite and >= 0.

    Returns
    -------
    float
        The heading command [rad], wrapped to (-pi, pi]. With no bearings, or a blind spot
        of zero half-width, it is ``wrap(preferred)``.

    Raises
    ------
    ValueError
        A non-finite or out-of-range argument (names ``preferred``, ``bearings``,
        ``fov_deg`` or ``margin_deg``).

    Examples
    --------
    >>> import math, swarmfly
    >>> swarmfly.blind_spot_heading(0.0, [math.pi / 2])  # already in view: no turn
    0.0
    >>> h = swarmfly.blind_spot_heading(0.0, [math.pi])  # straight behind: turn 20 + 5 deg
    >>> round(math.degrees(h), 9)
    25.0
    """
    b = as_array("bearings", bearings, (None,))
    return float(
        _core.blind_spot_heading(
            check_scalar("preferred", preferred),
            b.tolist(),
            check_scalar("fov_deg", fov_deg, positive=True, hi=360.0),
            check_scalar("margin_deg", margin_deg, nonnegative=True),
        )
    )


def braking_curve(r: float, a: float, p: float) -> float:
    """The braking curve D(r, a, p) of Vásárhelyi et al. 2018 (used by the baseline).

    Not an equation of the paper (Horyna et al. 2024): it is the alignment term's allowed
    velocity slack of the reactive baseline :class:`VasarhelyiController`,
    ``D = 0`` for ``r <= 0``, ``r p`` for ``0 < r p < a / p``, and
    ``sqrt(2 a r - a^2 / p^2)`` otherwise (constant deceleration ``a`` with a linear part
    of gain ``p`` near zero).

    Parameters
    ----------
    r : float
        Distance argument [m], finite, at most 1e150 in magnitude (any sign; the baseline
        passes ``d - r0_frict``).
    a : float
        Preferred deceleration [m/s^2], in [1e-150, 1e150] (the curve squares it).
    p : float
        Gain of the linear part [1/s], in [1e-150, 1e150].

    Returns
    -------
    float
        D [m/s], >= 0 and non-decreasing in ``r``.

    Raises
    ------
    ValueError
        A non-finite value, one beyond 1e150, or ``a <= 0`` / ``p <= 0`` (names ``r``, ``a``
        or ``p``).

    Examples
    --------
    >>> import swarmfly
    >>> swarmfly.braking_curve(-1.0, 4.16, 3.2), round(swarmfly.braking_curve(0.1, 4.16, 3.2), 12)
    (0.0, 0.32)
    """
    # Within the 1e150 bound of every input of the core: a = 1e200 had overflowed a^2 to a
    # NaN, r = 1e308 2 a r to inf (inside the bound the sqrt branch's terms stay finite).
    # and a, p at least 1e-150: a * a and p * p of 1e-300 and 1e-200 had underflowed to 0 / 0
    m = MAGNITUDE_MAX
    return float(
        _core.braking_curve(
            check_scalar("r", r, lo=-m, hi=m),
            check_scalar("a", a, lo=BRAKING_MIN, hi=m, why=_BRAKING_WHY),
            check_scalar("p", p, lo=BRAKING_MIN, hi=m, why=_BRAKING_WHY),
        )
    )


def limit_acceleration(
    params: FlockingParams, v_prev: ArrayLike, v_new: ArrayLike, dt: float
) -> NDArray[np.float64]:
    """Rows of ``v_new`` with ``v_new - v_prev`` clamped to ``params.a_max * dt`` in norm.

    The acceleration limit applied to the command ``v_d`` of eq:control after the law
    (not an equation of the paper; docs/model.md, "Limits and heading"): row-wise
    ``v_prev + dv * min(1, a_max dt / |dv|)`` with ``dv = v_new - v_prev``, i.e. the change
    keeps its direction and its norm is at most ``a_max * dt``. It is a separate step so
    that the law itself stays stateless (Algorithm 1 re-runs it for other UAVs).

    Parameters
    ----------
    params : FlockingParams
        Supplies ``a_max`` [m/s^2].
    v_prev : array_like (n, 2)
        Previous commands [m/s], finite, each entry at most 1e150 in magnitude.
    v_new : array_like (n, 2)
        New commands [m/s] (e.g. ``ControlOutput.v_d``), same shape and bounds.
    dt : float
        Control period [s], finite and >= 0 (``dt = 0`` returns ``v_prev``).

    Returns
    -------
    ndarray (n, 2)
        The limited commands [m/s].

    Raises
    ------
    ValueError
        ``params`` is not a :class:`FlockingParams` (names ``params``); a wrong shape or a
        non-finite / too large entry (names ``v_prev`` or ``v_new``); ``dt`` negative or not
        finite (names ``dt``).

    Examples
    --------
    >>> import swarmfly
    >>> p = swarmfly.FlockingParams()  # a_max = 3 m/s^2
    >>> swarmfly.limit_acceleration(p, [[0.0, 0.0]], [[5.0, 0.0]], dt=0.1).round(12).tolist()
    [[0.3, 0.0]]
    """
    # through to_core: its checks cover fields reassigned since construction (a_max = -3 had
    # turned the command around)
    a_max = _flocking(params).to_core().a_max
    a = as_array("v_prev", v_prev, (None, 2), magnitude=True)
    b = as_array("v_new", v_new, (a.shape[0], 2), magnitude=True)
    lim = a_max * check_scalar("dt", dt, nonnegative=True)
    dv = b - a
    norm = np.linalg.norm(dv, axis=1, keepdims=True)
    scale = np.where(norm > lim, lim / np.where(norm > 0, norm, 1.0), 1.0)
    return a + dv * scale
