"""World truth: B independent worlds of N UAVs each, stepped together in NumPy.

The UAVs are kinematic: the lateral velocity follows the commanded velocity with a
first-order response of time constant ``tau`` (the model the enhanced MRSE assumes in
eq:focal_model, ``e_d = exp(-dt / tau)``), limited in speed, acceleration and heading
rate; the height is held fixed (a rangefinder holds it on the real UAVs, so the problem
is lateral). The goal is either a static point known a priori or a moving target UAV
(tUAV) flying a straight, turning or evasive trajectory.

Truth lives here and only here: the sensors read it, the onboard stack never does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from .._validate import MAGNITUDE_MAX, TIME_MAX, check_period, check_scalar
from ._common import (
    check_choice,
    check_pair,
    check_positive_int,
    libm_atan2,
    libm_direction,
    libm_exp,
    wrap_angle,
)

__all__ = [
    "ACCELERATION_MAX",
    "DISTANCE_MAX",
    "SPEED_MAX",
    "DynamicsParams",
    "FormationParams",
    "GoalParams",
    "TargetParams",
    "World",
    "initial_positions",
]


#: Largest distance of the static goal and of the target's start from the swarm [m]: 100 km,
#: far beyond a battery-powered multirotor's flight (the paper's goal is 200 m away).
DISTANCE_MAX = 1e5

#: Largest speed of a UAV or of the target [m/s]: 100 m/s (360 km/h), faster than any
#: multirotor (the swarm's default speed limit is 8 m/s, the paper's v_D 5 m/s).
SPEED_MAX = 100.0

#: Largest lateral acceleration limit [m/s^2]: 100 m/s^2 (about 10 g), beyond any
#: multirotor's thrust-to-weight ratio (default 4 m/s^2).
ACCELERATION_MAX = 100.0


@dataclass
class DynamicsParams:
    """Kinematic UAV model (first-order velocity response).

    Attributes
    ----------
    tau : float
        Time constant of the velocity response [s] (eq:focal_model's ``tau``). Default 0.5 s,
        a typical closed-loop response of the MRS position controller on an X500 frame.
    v_max : float
        Speed limit [m/s], at most ``SPEED_MAX`` = 100 m/s. Default 8 m/s (above v_D = 5 m/s
        so formation control has room).
    a_max : float
        Lateral acceleration limit [m/s^2], at most ``ACCELERATION_MAX`` = 100 m/s^2.
        Default 4 m/s^2.
    heading_rate_max : float
        Heading rate limit [rad/s]. Default pi/2 (90 deg/s).
    height : float
        Fixed flight height [m], recorded only. Default 3 m.
    substeps : int
        Integration substeps per control period. Default 1 (the velocity response is exact
        per substep; more substeps only refine where a limit is active). The scenario
        (:class:`~swarmfly.sim.SimConfig`) bounds it: substeps of at least ``MIN_STEP`` =
        0.1 ms, and one period's gust draws within ``MEMORY_LIMIT``.
    tau_spread : float
        Per-UAV spread of ``tau``: each UAV's time constant is ``tau exp(tau_spread n)``,
        ``n ~ N(0, 1)`` drawn once. Default 0.15. Real airframes differ; the communication-less
        velocity estimator (Algorithm 1) assumes they do not. At most 1 (then 3-sigma
        airframes respond 20x faster or slower than nominal, beyond any fleet of one
        airframe model).
    gust_sigma : float
        Standard deviation of the velocity disturbance (wind gusts, tracking error) added to
        the first-order response [m/s], a Gauss-Markov process per UAV and axis, starting
        at 0. Default 0.3 m/s. At most ``v_max``: a larger disturbance would dominate the
        commanded motion (the UAV would not be under control).
    gust_tau : float
        Correlation time of the disturbance [s]. Default 2 s.
    """

    tau: float = 0.5
    v_max: float = 8.0
    a_max: float = 4.0
    heading_rate_max: float = math.pi / 2
    height: float = 3.0
    substeps: int = 1
    tau_spread: float = 0.15
    gust_sigma: float = 0.3
    gust_tau: float = 2.0

    def __post_init__(self) -> None:
        self.tau = check_scalar("dynamics.tau", self.tau, positive=True)
        self.tau_spread = check_scalar(
            "dynamics.tau_spread", self.tau_spread, nonnegative=True, hi=1.0
        )
        self.gust_tau = check_scalar("dynamics.gust_tau", self.gust_tau, positive=True)
        self.v_max = check_scalar("dynamics.v_max", self.v_max, positive=True, hi=SPEED_MAX)
        self.gust_sigma = check_scalar(
            "dynamics.gust_sigma", self.gust_sigma, nonnegative=True, hi=self.v_max
        )
        self.a_max = check_scalar("dynamics.a_max", self.a_max, positive=True, hi=ACCELERATION_MAX)
        self.heading_rate_max = check_scalar(
            "dynamics.heading_rate_max", self.heading_rate_max, positive=True
        )
        self.height = check_scalar("dynamics.height", self.height, nonnegative=True)
        self.substeps = check_positive_int("dynamics.substeps", self.substeps)

    def to_core(self) -> Any:
        """The C++ ``DynamicsParams`` of the integration kernel (``tau`` is per UAV, apart)."""
        self.__post_init__()  # re-check fields reassigned since construction
        c = _core.DynamicsParams()
        for name in ("v_max", "a_max", "heading_rate_max", "substeps", "gust_sigma", "gust_tau"):
            setattr(c, name, getattr(self, name))
        c.validate()
        return c


@dataclass
class FormationParams:
    """Initial placement of the swarm.

    Attributes
    ----------
    layout : str
        ``"grid"``: a triangular lattice filled row by row, rows perpendicular to the
        goal direction (compact, like the take-off area of the paper's experiments);
        ``"random"``: uniform in a disc of the lattice's area, redrawn until no pair is
        closer than ``min_separation``.
    spacing : float
        Lattice spacing [m]. Default 13 m (the paper's d_des).
    jitter : float
        Standard deviation of the Gaussian jitter added to each lattice position [m]. Default 1 m.

        ``spacing``, ``jitter`` and ``min_separation`` are at most ``DISTANCE_MAX`` = 100 km.
    min_separation : float
        Smallest allowed initial distance [m] (``random`` layout). Default 5 m.
    """

    layout: str = "grid"
    spacing: float = 13.0
    jitter: float = 1.0
    min_separation: float = 5.0

    def __post_init__(self) -> None:
        self.layout = check_choice("formation.layout", self.layout, ("grid", "random"))
        d = DISTANCE_MAX
        self.spacing = check_scalar("formation.spacing", self.spacing, positive=True, hi=d)
        self.jitter = check_scalar("formation.jitter", self.jitter, nonnegative=True, hi=d)
        self.min_separation = check_scalar(
            "formation.min_separation", self.min_separation, nonnegative=True, hi=d
        )


@dataclass
class TargetParams:
    """The moving target UAV (tUAV) of the interception scenario.

    Attributes
    ----------
    trajectory : str
        ``"straight"`` (constant velocity), ``"turning"`` (constant turn rate ``turn_rate``,
        a circle of radius ``speed / turn_rate``) or ``"evasive"`` (random heading changes
        of ``evasive_turn_min..evasive_turn_max`` rad at exponentially distributed intervals
        of mean ``evasive_period`` s, plus turning away from the swarm centroid when it comes
        closer than ``flee_distance``), always limited to ``turn_rate_max``.
    start : (float, float)
        Start position relative to the swarm centroid at t = 0, in goal-direction axes
        (x along the initial goal direction) [m], at most ``DISTANCE_MAX`` = 100 km away.
        Default (40, 0).
    speed : float
        Target speed [m/s], at most ``SPEED_MAX`` = 100 m/s. Default 3 m/s (slower
        than v_D so the swarm can close in).
    heading : float
        Initial heading [rad], in the same goal-direction axes. Default 0.
    turn_rate : float
        Turn rate of the ``turning`` trajectory [rad/s]. Default 0.05 rad/s.
    turn_rate_max : float
        Heading-rate limit of the target [rad/s]. Default 0.3 rad/s.
    evasive_period, evasive_turn_min, evasive_turn_max : float
        Mean interval [s] and size range [rad] of evasive heading changes. Defaults
        12 s, 0.5 rad, 1.5 rad.
    flee_distance : float
        Evasive target turns away from the swarm centroid when nearer than this [m].
        Default 20 m.
    """

    trajectory: str = "straight"
    start: tuple[float, float] = (40.0, 0.0)
    speed: float = 3.0
    heading: float = 0.0
    turn_rate: float = 0.05
    turn_rate_max: float = 0.3
    evasive_period: float = 12.0
    evasive_turn_min: float = 0.5
    evasive_turn_max: float = 1.5
    flee_distance: float = 20.0

    def __post_init__(self) -> None:
        self.trajectory = check_choice(
            "goal.target.trajectory", self.trajectory, ("straight", "turning", "evasive")
        )
        self.start = check_pair("goal.target.start", self.start, DISTANCE_MAX)
        self.speed = check_scalar("goal.target.speed", self.speed, nonnegative=True, hi=SPEED_MAX)
        self.heading = check_scalar("goal.target.heading", self.heading)
        self.turn_rate = check_scalar("goal.target.turn_rate", self.turn_rate)
        self.turn_rate_max = check_scalar(
            "goal.target.turn_rate_max", self.turn_rate_max, positive=True
        )
        self.evasive_period = check_scalar(
            "goal.target.evasive_period", self.evasive_period, positive=True
        )
        self.evasive_turn_min = check_scalar(
            "goal.target.evasive_turn_min", self.evasive_turn_min, nonnegative=True
        )
        self.evasive_turn_max = check_scalar(
            "goal.target.evasive_turn_max", self.evasive_turn_max, lo=self.evasive_turn_min
        )
        self.flee_distance = check_scalar(
            "goal.target.flee_distance", self.flee_distance, nonnegative=True
        )


@dataclass
class GoalParams:
    """What the swarm flies to.

    Attributes
    ----------
    kind : str
        ``"static"``: a fixed goal known a priori (the paper's first experiment);
        ``"target"``: a moving target UAV (the paper's interception experiment).
    position : (float, float)
        Static goal relative to the swarm centroid at t = 0 [m], world axes (x = east), at
        most ``DISTANCE_MAX`` = 100 km away. Default (200, 0): "over 200 m" (sec. III-A).
    target : TargetParams
        The target's trajectory (``kind = "target"``); its ``start`` and ``heading`` are
        expressed in axes whose x points along ``position``.
    """

    kind: str = "static"
    position: tuple[float, float] = (200.0, 0.0)
    target: TargetParams = field(default_factory=TargetParams)

    def __post_init__(self) -> None:
        self.kind = check_choice("goal.kind", self.kind, ("static", "target"))
        self.position = check_pair("goal.position", self.position, DISTANCE_MAX)
        if math.hypot(*self.position) == 0.0:
            raise ValueError("goal.position: must not be the start centroid (0, 0)")
        if not isinstance(self.target, TargetParams):
            raise ValueError(f"goal.target: must be a TargetParams table, got {self.target!r}")


def initial_positions(
    n_worlds: int, n_agents: int, params: FormationParams, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Start positions ``(B, N, 2)``, centroid at the origin, lattice rows along y.

    The ``grid`` layout is a triangular lattice of ``ceil(sqrt(N))`` columns filled
    row by row (rows stacked along -x, i.e. away from a goal on +x), so that density
    is constant in N: the benchmark's "constant density" scaling relies on this.
    """
    s = params.spacing
    if params.layout == "grid":
        cols = math.ceil(math.sqrt(n_agents))
        k = np.arange(n_agents)
        row, col = k // cols, k % cols
        x = -row * s * math.sqrt(3) / 2
        y = (col + 0.5 * (row % 2)) * s
        base = np.stack([x, y], axis=1)
        base -= base.mean(axis=0)
        p = base[None] + rng.normal(0.0, params.jitter, (n_worlds, n_agents, 2))
    else:
        radius = s * math.sqrt(n_agents * math.sqrt(3) / 2 / math.pi) + s / 2
        p = np.empty((n_worlds, n_agents, 2))
        for b in range(n_worlds):
            for _ in range(1000):
                r = radius * np.sqrt(rng.random(n_agents))
                a = rng.uniform(-math.pi, math.pi, n_agents)
                q = r[:, None] * libm_direction(a)
                d = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(n_agents) * 1e9
                if d.min() >= params.min_separation:
                    break
            else:
                raise ValueError(
                    "formation.min_separation: cannot place the agents that far apart "
                    f"in a disc of radius {radius:.1f} m"
                )
            p[b] = q
    return p - p.mean(axis=1, keepdims=True)


class World:
    """Truth of B worlds x N UAVs (and one target per world), stepped in lockstep.

    Parameters
    ----------
    n_worlds, n_agents : int
        B and N (both >= 1).
    dynamics : DynamicsParams
        UAV kinematics.
    formation : FormationParams
        Initial placement.
    goal : GoalParams
        Static goal or moving target.
    rng : numpy.random.Generator
        Source of the formation jitter and of the evasive target's decisions.

    Attributes
    ----------
    t : float
        Current time [s].
    p, v : (B, N, 2) float64
        Positions [m] and velocities [m/s], world frame (ENU, origin at the initial centroid).
    heading : (B, N) float64
        Headings [rad] (0 = east, counter-clockwise).
    start : (B, N, 2) float64
        Start positions: the origin of each agent's frame L.
    goal : (B, 2) float64
        Static goal position (NaN when the goal is a target).
    target_p, target_v : (B, 2) float64
        Target position and velocity (NaN when the goal is static).
    p_prev, heading_prev, target_p_prev : arrays
        The same at the start of the last step (sensors interpolate inside the period).
    """

    def __init__(
        self,
        n_worlds: int,
        n_agents: int,
        dynamics: DynamicsParams,
        formation: FormationParams,
        goal: GoalParams,
        rng: np.random.Generator,
    ) -> None:
        self.n_worlds = check_positive_int("n_worlds", n_worlds)
        self.n_agents = check_positive_int("n_agents", n_agents)
        self.dynamics = dynamics
        self.goal_params = goal
        self._rng = rng
        B, N = self.n_worlds, self.n_agents
        self.t = 0.0
        self.p = initial_positions(B, N, formation, rng)
        gdir = np.asarray(goal.position) / math.hypot(*goal.position)
        # Rotate the lattice so that its rows are perpendicular to the goal direction.
        c, s = gdir
        rot = np.array([[c, -s], [s, c]])
        self.p = self.p @ rot.T
        self.v = np.zeros((B, N, 2))
        self.u = np.zeros((B, N, 2))  # the first-order response (v = u + gust)
        self.gust = np.zeros((B, N, 2))
        with np.errstate(over="ignore"):  # an overflow is refused just below, naming the keys
            self.tau_i = dynamics.tau * libm_exp(
                dynamics.tau_spread * rng.standard_normal((B, N, 1))
            )
        if not (np.isfinite(self.tau_i).all() and (self.tau_i > 0).all()):
            raise ValueError(
                "dynamics.tau, dynamics.tau_spread: a UAV's time constant "
                "tau exp(tau_spread n) is not a positive finite number; lower them"
            )
        self.heading = np.full((B, N), math.atan2(s, c))
        self.start = self.p.copy()
        self.is_target = goal.kind == "target"
        if self.is_target:
            tp = goal.target
            self.goal = np.full((B, 2), np.nan)
            self.target_p = np.tile(rot @ np.asarray(tp.start), (B, 1))
            self.target_heading = np.full(B, tp.heading + math.atan2(s, c))
            self.target_v = tp.speed * libm_direction(self.target_heading)
            self._target_goal_heading = self.target_heading.copy()
            self._next_evasion = rng.exponential(tp.evasive_period, B)
        else:
            self.goal = np.tile(np.asarray(goal.position, dtype=float), (B, 1))
            self.target_p = np.full((B, 2), np.nan)
            self.target_v = np.full((B, 2), np.nan)
            self.target_heading = np.full(B, np.nan)
        self.p_prev = self.p.copy()
        self.v_prev = self.v.copy()
        self.heading_prev = self.heading.copy()
        self.target_p_prev = self.target_p.copy()
        self.acc_mean = np.zeros((B, N, 2))
        self._tau_flat = np.ascontiguousarray(self.tau_i[..., 0])
        self._core_params = dynamics.to_core()
        # exp(-h / tau_i) of the kernel for the last dt (the same bits as the kernel's own):
        # tau_i is fixed, so one exp per UAV per run instead of per period
        self._decay_dt: float | None = None
        self._decay: NDArray[np.float64] | None = None

    # ------------------------------------------------------------------ stepping
    def step(self, v_cmd: ArrayLike, heading_cmd: ArrayLike, dt: float) -> None:
        """Advance all worlds by one control period ``dt`` under the given commands.

        Parameters
        ----------
        v_cmd : (B, N, 2) float64
            Commanded lateral velocity [m/s] (clipped to ``v_max``).
        heading_cmd : (B, N) float64
            Commanded heading [rad]; NaN keeps the current heading.
        dt : float
            Control period [s] (> 0).

        Notes
        -----
        Per substep ``h = dt / substeps``: the response ``u* = v_c + (u - v_c) exp(-h / tau_i)``
        (exact first-order response with the UAV's own ``tau_i``), its change clipped to
        ``a_max h`` and its speed to ``v_max``; the velocity is ``v = u + gust`` (Gauss-Markov
        disturbance); position by the trapezoid rule; heading moves toward its command by at
        most ``heading_rate_max h``. ``acc_mean`` is the mean acceleration over the period.
        """
        # At most 1e10 s and 1e150 m/s, the core's bounds: dt = 1e300 or a command of 1e300
        # had flown the UAVs to 5e299 m (and dt = True had been a step of 1 s).
        # (Lean checks, as before them: this runs every period, and as_array's general ones
        # had cost 16 us of a 6-UAV world's 11 us step.)
        if isinstance(dt, bool) or not (
            isinstance(dt, (int, float)) and math.isfinite(dt) and 0 < dt <= TIME_MAX
        ):
            dt = check_period("dt", dt)  # raises, naming dt and its bounds
        B, N = self.n_worlds, self.n_agents
        vc = np.ascontiguousarray(v_cmd, dtype=np.float64)
        hc = np.ascontiguousarray(heading_cmd, dtype=np.float64)
        if vc.shape != (B, N, 2):
            raise ValueError(f"v_cmd: must have shape {(B, N, 2)}, got {vc.shape}")
        if hc.shape != (B, N):
            raise ValueError(f"heading_cmd: must have shape {(B, N)}, got {hc.shape}")
        if not (np.abs(vc) <= MAGNITUDE_MAX).all():  # False for NaN too
            raise ValueError("v_cmd: must be finite and at most 1e150 in magnitude")
        if np.isinf(hc).any():
            raise ValueError("heading_cmd: must be finite or NaN")
        dyn = self.dynamics
        noise = self._rng.standard_normal((dyn.substeps, B, N, 2)) if dyn.gust_sigma > 0 else None
        self.p_prev, self.v_prev, self.heading_prev = self.p, self.v, self.heading
        self.target_p_prev = self.target_p.copy()
        if dt != self._decay_dt:
            self._decay = _core.dynamics_decay(self._core_params, float(dt), self._tau_flat)
            self._decay_dt = dt
        # C++ kernel (value checks before any change); the NumPy loop it replaces is
        # swarmfly.reference.world.step_dynamics, equal to it to 1e-12 (tests/python/test_sim.py).
        self.p, self.v, self.u, self.gust, self.heading, self.acc_mean = _core.step_dynamics(
            self._core_params,
            float(dt),
            vc,
            hc,
            self._tau_flat,
            noise,
            self.p,
            self.v,
            self.u,
            self.gust,
            self.heading,
            self._decay,
        )
        if self.is_target:
            self._step_target(dt)
        self.t += dt

    def _step_target(self, dt: float) -> None:
        tp = self.goal_params.target
        n_sub = self.dynamics.substeps
        h = dt / n_sub
        # The swarm's centroid at each substep's start, where the evasive target decides
        # (linear between the period's ends): the UAVs have already flown the period, and
        # their end positions had made it flee a period early.
        if tp.trajectory == "evasive":
            c0 = self.p_prev.mean(axis=1)
            dc = self.p.mean(axis=1) - c0
        for s in range(n_sub):
            if tp.trajectory == "turning":
                self._target_goal_heading = self.target_heading + tp.turn_rate * h
            elif tp.trajectory == "evasive":
                self._next_evasion -= h
                fire = self._next_evasion <= 0.0
                if np.any(fire):
                    k = int(fire.sum())
                    size = self._rng.uniform(tp.evasive_turn_min, tp.evasive_turn_max, k)
                    sign = np.where(self._rng.random(k) < 0.5, -1.0, 1.0)
                    self._target_goal_heading[fire] = self.target_heading[fire] + sign * size
                    self._next_evasion[fire] = self._rng.exponential(tp.evasive_period, k)
                away = self.target_p - (c0 + dc * (s / n_sub))
                near = np.hypot(away[:, 0], away[:, 1]) < tp.flee_distance
                if np.any(near):
                    self._target_goal_heading[near] = libm_atan2(away[near, 1], away[near, 0])
            err = wrap_angle(self._target_goal_heading - self.target_heading)
            self.target_heading = wrap_angle(
                self.target_heading + np.clip(err, -tp.turn_rate_max * h, tp.turn_rate_max * h)
            )
            vel = tp.speed * libm_direction(self.target_heading)
            self.target_p = self.target_p + 0.5 * (self.target_v + vel) * h
            self.target_v = vel

    # ------------------------------------------------------------------ views
    def p_local(self) -> NDArray[np.float64]:
        """True positions in each agent's own frame L (origin at its start), ``(B, N, 2)``."""
        return self.p - self.start

    def goal_local(self) -> NDArray[np.float64]:
        """The static goal in each agent's frame L, ``(B, N, 2)``; NaN for a target goal."""
        # goal[:, None, :] - start, the same values; NumPy broadcasts a (B, 1, 2) operand
        # over the middle axis ~3x slower than this repeat and in-place subtraction (built
        # for every sensor frame)
        out = np.repeat(self.goal, self.start.shape[1], axis=0).reshape(self.start.shape)
        out -= self.start
        return out

    def centroid(self) -> NDArray[np.float64]:
        """Swarm centroid ``(B, 2)``."""
        return self.p.mean(axis=1)

    def state(self) -> dict[str, Any]:
        """A copy of the truth arrays, for logging."""
        return {
            "p": self.p.copy(),
            "v": self.v.copy(),
            "heading": self.heading.copy(),
            "target_p": self.target_p.copy(),
        }
