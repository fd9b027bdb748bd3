"""The batched onboard stack: every UAV of every world, stepped in one C++ call.

Each agent runs its own neighbour filter bank (eq:model .. eq:pred), neighbour selection
and flocking controller (eq:control, eq:position_error, eq:weight, eq:vg), Enhanced MRSE
(eq:focal_model) with adaptive VIO fusion (eq:lambda, eq:lambdat, eq:fusion) and, without
communication, the velocity estimator of Algorithm 1 (eq:ve). The stack takes sensor
arrays only (:class:`SensorFrame`, contract C3): it never sees world truth.

Order of events inside one control period ``(t_prev, t]`` of one agent (the simulation
must produce its sensor rows in the same sense; see ``docs/model/stack.md``):

1. UVDAR rows and velocity messages are sorted by stamp (positions before velocities at
   equal stamps). For each stamp: each observed track's prior position minus ``z`` gives a
   self-position sample x^U; the samples update the MRSE position (h_p of H^f) after the
   MRSE is predicted to the stamp with the last command ``v_d``; each track is updated with
   ``z`` transformed into L by the self position at the stamp (the last fused position
   advanced by the last fused velocity); velocity messages update the sender's track (h_v).
2. MRSE predicted to ``t``; IMU acceleration update (h_a).
3. VIO fusion: lambda_e (eq:lambdat), lambda (eq:lambda), fused p, v, a (eq:fusion).
4. Bank predicted to ``t``; target track updated (if the goal is a target); without
   communication, Algorithm 1's continued estimates update the tracks' velocities (a
   restarted one is the bank's own velocity: not fused).
5. Relative states (track minus fused self state) -> neighbour selection -> flocking
   command ``v_d`` and heading; acceleration limit against the previous command.

Examples
--------
>>> import swarmfly
>>> from swarmfly.stack import OnboardStack, SensorFrame, StackParams
>>> stack = OnboardStack(n_worlds=2, n_agents=3, params=StackParams(), comm=True)
>>> frame = SensorFrame.blank(t=0.1, n_worlds=2, n_agents=3, goal_L=[[100.0, 0.0]])
>>> out = stack.step(frame)
>>> out.v_cmd.shape
(2, 3, 2)
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._validate import (
    INT32_MAX,
    MAGNITUDE_MAX,
    BuiltFromParams,
    as_array,
    as_bool_array,
    as_int_array,
    check_allocation,
    check_bool,
    check_int,
    check_period,
    check_sigma,
    check_time,
    first_index,
    spd2_fault,
)
from .control import FlockingParams
from .filters import BankStats, NeighbourFilterParams
from .mrse import AdaptiveFusionParams, EnhancedMrseParams
from .velocity import VelocityEstimatorParams

__all__ = ["OnboardStack", "SensorFrame", "StackOutput", "StackParams"]


def _target_filter_default() -> NeighbourFilterParams:
    return NeighbourFilterParams(timeout=5.0)


@dataclass
class StackParams:
    """Parameters of the whole onboard stack: the components' own plus their wiring.

    Parameters
    ----------
    flocking : FlockingParams
        Neighbour selection and the flocking law (eq:control .. eq:vg), with the speed
        limit ``v_max`` and the acceleration limit ``a_max`` applied to the command.
    mrse : EnhancedMrseParams
        The focal-UAV filter of eq:focal_model. Its default keeps the paper's A
        (``velocity_from_acceleration=True``, for reproduction), which counts a commanded
        acceleration twice; docs/model/mrse.md recommends ``False`` for a stack that does
        not reproduce the paper exactly.
    fusion : AdaptiveFusionParams
        The adaptive VIO fusion (eq:lambda, eq:lambdat, eq:fusion).
    velocity : VelocityEstimatorParams
        Algorithm 1 and eq:ve, run without communication. Its ``flocking`` field is
        ignored: the estimator assumes the swarm runs this stack's own law (homogeneity),
        so ``flocking`` above is used. Its ``model_sigma`` (0.3 m/s) makes the neighbour
        tracks claim too little (NEES about 11, against 2 for a consistent filter); 1.0
        brings it to the communicating stack's, about 4.5 (docs/model/sim.md, "What the
        packaged stack's tracks claim").
    bank : NeighbourFilterParams
        Every agent's neighbour filter bank (eq:model .. eq:pred).
    target : NeighbourFilterParams
        The filter that tracks a moving target (default: the bank's, with a 5 s timeout).
    imu_sigma : float
        Standard deviation [m/s^2] claimed for the IMU lateral acceleration (h_a of H^f),
        > 0 and at most 1e15 (its square is a filter variance, at most 1e30).
    nominal_period : float
        Length [s] assumed for the first period (there is no previous stamp), > 0 and at
        most 1e10 s (the filters' time bound).
    comm_velocity_sigma : float
        Standard deviation [m/s] claimed for a communicated velocity (h_v update), > 0
        and at most 1e15.
    velocity_estimator : bool
        Without communication, run Algorithm 1 and feed its continued estimates to the
        bank (a restarted one is the bank's own velocity: not fused).
        ``False``: no velocity measurements at all without communication.
    fuse_vio : bool
        Fuse VIO with the MRSE. ``False``: the self state is the MRSE alone (lambda = 0).
    """

    flocking: FlockingParams = field(default_factory=FlockingParams)
    mrse: EnhancedMrseParams = field(default_factory=EnhancedMrseParams)
    fusion: AdaptiveFusionParams = field(default_factory=AdaptiveFusionParams)
    velocity: VelocityEstimatorParams = field(default_factory=VelocityEstimatorParams)
    bank: NeighbourFilterParams = field(default_factory=NeighbourFilterParams)
    target: NeighbourFilterParams = field(default_factory=_target_filter_default)
    imu_sigma: float = 0.5
    nominal_period: float = 0.1
    comm_velocity_sigma: float = 0.3
    velocity_estimator: bool = True
    fuse_vio: bool = True

    def __post_init__(self) -> None:
        for name, cls in (
            ("flocking", FlockingParams),
            ("mrse", EnhancedMrseParams),
            ("fusion", AdaptiveFusionParams),
            ("velocity", VelocityEstimatorParams),
            ("bank", NeighbourFilterParams),
            ("target", NeighbourFilterParams),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(
                    f"{name}: must be a {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )
        # The sigmas' squares are R of the MRSE and the bank (at most VARIANCE_MAX); the
        # first period's length is a filter interval (at most TIME_MAX).
        self.imu_sigma = check_sigma("imu_sigma", self.imu_sigma)
        self.nominal_period = check_period("nominal_period", self.nominal_period)
        self.comm_velocity_sigma = check_sigma("comm_velocity_sigma", self.comm_velocity_sigma)
        for name in ("velocity_estimator", "fuse_vio"):
            setattr(self, name, check_bool(name, getattr(self, name)))

    def to_core(self) -> _core.StackParams:
        """The C++ options struct (validated once more on the C++ side)."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.StackParams()
        p.flocking = self.flocking.to_core()
        p.mrse = self.mrse.to_core()
        p.fusion = self.fusion.to_core()
        p.velocity = self.velocity.to_core()
        p.bank = self.bank.to_core()
        p.target = self.target.to_core()
        p.imu_sigma = self.imu_sigma
        p.nominal_period = self.nominal_period
        p.comm_velocity_sigma = self.comm_velocity_sigma
        p.velocity_estimator = self.velocity_estimator
        p.fuse_vio = self.fuse_vio
        p.validate()
        return p

    def replace(self, **changes: Any) -> StackParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------------------------------
# input conversion helpers


def _idx(name: str, value: ArrayLike, m: int | None, hi: int) -> NDArray[np.int32]:
    arr = as_int_array(name, value, (m,))
    if arr.size:
        bad = (arr < 0) | (arr >= hi)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"{name}: index {int(arr[i])} at row {i} out of range [0, {hi})")
    return arr.astype(np.int32)


def _spd_where(name: str, R: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
    """Every 2x2 matrix of R (..., 2, 2) selected by mask must be finite, at most
    MAGNITUDE_MAX in magnitude (beyond, the determinant overflows to inf and passes the
    positive-definite test: a UVDAR R of 1e160 had flown the stack to NaN), symmetric, SPD."""
    sel = R[mask]
    if sel.size == 0:
        return
    flat_idx = np.argwhere(mask)
    ok = np.all(np.abs(sel) <= MAGNITUDE_MAX, axis=(1, 2))
    if not np.all(ok):
        i = int(np.argmax(~ok))
        raise ValueError(
            f"{name}: must be finite and at most 1e150 in magnitude (its determinant "
            f"overflows beyond), matrix {tuple(flat_idx[i])} is {sel[i].tolist()}"
        )
    fault = spd2_fault(sel)
    if fault is not None:
        i, what = fault
        raise ValueError(
            f"{name}: must be {what}, matrix {tuple(int(k) for k in flat_idx[i])} "
            f"is {sel[i].tolist()}"
        )


def _finite_where(name: str, a: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
    bad = mask & ~np.all(np.isfinite(a), axis=-1)
    if np.any(bad):
        i = first_index(bad)
        raise ValueError(f"{name}: must be finite at {i}, got {a[i].tolist()}")


def _broadcast_goal(goal_L: ArrayLike, shape: tuple[int, int, int]) -> NDArray[np.float64]:
    """``goal_L`` of :meth:`SensorFrame.blank` broadcast to (B, N, 2); NaN means "target"."""
    g = as_array("goal_L", goal_L, finite=False)
    try:
        return np.broadcast_to(g, shape).copy()
    except ValueError:
        raise ValueError(f"goal_L: must broadcast to shape {shape}, got {g.shape}") from None


@dataclass
class SensorFrame:
    """Everything the UAVs sensed during one control period ending at time ``t`` (C3).

    ``B`` worlds x ``N`` agents (taken from ``imu_acc``), ``M`` UVDAR rows, ``K`` velocity
    messages. Agent indices are within a world; an agent's index is its UAV id. Every
    position is in the axes of L (ENU, parallel for all agents); each agent's own L has its
    origin at the agent's start position. The constructor converts and checks every field
    and raises ValueError naming the field.

    Parameters
    ----------
    t : float
        End of the control period [s], finite and >= 0.
    obs_world, obs_observer, obs_observed : int array (M,)
        World, observing agent and observed agent (= the observed UAV's id) of each UVDAR
        row; observer != observed.
    obs_t : array (M,)
        Stamps, finite, ``>= 0`` and ``<= t``.
    obs_z : array (M, 2)
        Measured relative position, observed minus observer [m].
    obs_R : array (M, 2, 2)
        The covariance the sensor claims (symmetric positive definite).
    imu_acc : array (B, N, 2)
        Latest lateral acceleration sample of each agent [m/s^2].
    vio_p, vio_v, vio_a : array (B, N, 2)
        VIO position, velocity, acceleration in the agent's L (may be NaN where not ok).
    vio_count : int array (B, N)
        c_f of eq:lambdat: currently tracked features (>= 0).
    vio_age_sum : array (B, N)
        sum of t_i of eq:lambdat [s] (>= 0).
    vio_ok : bool array (B, N)
        False: VIO declared failed (lambda_e = 0).
    comm_world, comm_receiver, comm_sender : int array (K,)
        World, receiving and sending agent of each velocity message. A stack built with
        ``comm=False`` refuses a frame with K > 0, and any stack a message repeated in a
        frame (the same receiver, sender and stamp: it would be applied twice).
    comm_t : array (K,)
        Stamp of each message, finite, ``>= 0`` and ``<= t``.
    comm_v : array (K, 2)
        The sender's velocity [m/s].
    goal_L : array (B, N, 2)
        The static goal in the agent's own L, or NaN (both components) when the goal is
        the target.
    target_z : array (B, N, 2)
        Measured target position relative to the agent (used where ``target_seen``).
    target_R : array (B, N, 2, 2)
        Its covariance (SPD where ``target_seen``).
    target_seen : bool array (B, N)
        The agent measured the target in this period.
    """

    t: float
    obs_world: NDArray[np.int32]
    obs_observer: NDArray[np.int32]
    obs_observed: NDArray[np.int32]
    obs_t: NDArray[np.float64]
    obs_z: NDArray[np.float64]
    obs_R: NDArray[np.float64]
    imu_acc: NDArray[np.float64]
    vio_p: NDArray[np.float64]
    vio_v: NDArray[np.float64]
    vio_a: NDArray[np.float64]
    vio_count: NDArray[np.int32]
    vio_age_sum: NDArray[np.float64]
    vio_ok: NDArray[np.bool_]
    comm_world: NDArray[np.int32]
    comm_receiver: NDArray[np.int32]
    comm_sender: NDArray[np.int32]
    comm_t: NDArray[np.float64]
    comm_v: NDArray[np.float64]
    goal_L: NDArray[np.float64]
    target_z: NDArray[np.float64]
    target_R: NDArray[np.float64]
    target_seen: NDArray[np.bool_]

    def __post_init__(self) -> None:
        # Stamps are >= 0 as in every component (the stack's time is 0 before its first step).
        self.t = check_time("t", self.t)
        imu = as_array("imu_acc", self.imu_acc)
        if imu.ndim != 3 or imu.shape[2] != 2 or imu.shape[0] < 1 or imu.shape[1] < 1:
            raise ValueError(f"imu_acc: must have shape (B, N, 2) with B, N >= 1, got {imu.shape}")
        self.imu_acc = imu
        B, N = imu.shape[:2]
        bn = (B, N)

        # UVDAR rows
        obs_world = np.asarray(self.obs_world)
        if obs_world.ndim != 1:
            raise ValueError(f"obs_world: must have shape (M,), got {obs_world.shape}")
        M = obs_world.shape[0]
        self.obs_world = _idx("obs_world", obs_world, M, B)
        self.obs_observer = _idx("obs_observer", self.obs_observer, M, N)
        self.obs_observed = _idx("obs_observed", self.obs_observed, M, N)
        if np.any(self.obs_observer == self.obs_observed):
            i = int(np.argmax(self.obs_observer == self.obs_observed))
            raise ValueError(f"obs_observed: row {i}: an agent cannot observe itself")
        self.obs_t = as_array("obs_t", self.obs_t, (M,), nonnegative=True)
        if np.any(self.obs_t > self.t):
            i = int(np.argmax(self.obs_t > self.t))
            raise ValueError(f"obs_t: row {i} is {self.obs_t[i]!r}, after t = {self.t!r}")
        self.obs_z = as_array("obs_z", self.obs_z, (M, 2))
        self.obs_R = as_array("obs_R", self.obs_R, (M, 2, 2), finite=False)
        _spd_where("obs_R", self.obs_R, np.ones(M, dtype=bool))

        # IMU, VIO
        self.vio_ok = as_bool_array("vio_ok", self.vio_ok, bn)
        for name in ("vio_p", "vio_v", "vio_a"):
            a = as_array(name, getattr(self, name), (B, N, 2), finite=False)
            _finite_where(name, a, self.vio_ok)
            setattr(self, name, a)
        # int32 range checked before the cast; C_f is checked by the core where vio_ok.
        count = as_int_array("vio_count", self.vio_count, bn, lo=-INT32_MAX - 1, hi=INT32_MAX)
        if np.any((count < 0) & self.vio_ok):
            at = first_index((count < 0) & self.vio_ok)
            raise ValueError(f"vio_count: must be >= 0 where vio_ok, got {count[at]} at {at}")
        self.vio_count = count.astype(np.int32)
        ages = as_array("vio_age_sum", self.vio_age_sum, bn, finite=False)
        bad = self.vio_ok & ~(np.isfinite(ages) & (ages >= 0))
        if np.any(bad):
            at = first_index(bad)
            raise ValueError(f"vio_age_sum: must be finite and >= 0 at {at}, got {ages[at]!r}")
        self.vio_age_sum = ages

        # communication
        comm_world = np.asarray(self.comm_world)
        if comm_world.ndim != 1:
            raise ValueError(f"comm_world: must have shape (K,), got {comm_world.shape}")
        K = comm_world.shape[0]
        self.comm_world = _idx("comm_world", comm_world, K, B)
        self.comm_receiver = _idx("comm_receiver", self.comm_receiver, K, N)
        self.comm_sender = _idx("comm_sender", self.comm_sender, K, N)
        if np.any(self.comm_receiver == self.comm_sender):
            i = int(np.argmax(self.comm_receiver == self.comm_sender))
            raise ValueError(f"comm_sender: row {i}: an agent does not message itself")
        self.comm_t = as_array("comm_t", self.comm_t, (K,), nonnegative=True)
        if np.any(self.comm_t > self.t):
            i = int(np.argmax(self.comm_t > self.t))
            raise ValueError(f"comm_t: row {i} is {self.comm_t[i]!r}, after t = {self.t!r}")
        self.comm_v = as_array("comm_v", self.comm_v, (K, 2))

        # goal / target
        goal = as_array("goal_L", self.goal_L, (B, N, 2), finite=False)
        fin, nan = np.isfinite(goal), np.isnan(goal)
        bad = ~(np.all(fin, axis=-1) | np.all(nan, axis=-1))
        if np.any(bad):
            at = first_index(bad)
            raise ValueError(
                f"goal_L: must be finite, or NaN in both components (goal is the target), "
                f"at {at} got {goal[at].tolist()}"
            )
        self.goal_L = goal
        self.target_seen = as_bool_array("target_seen", self.target_seen, bn)
        self.target_z = as_array("target_z", self.target_z, (B, N, 2), finite=False)
        _finite_where("target_z", self.target_z, self.target_seen)
        self.target_R = as_array("target_R", self.target_R, (B, N, 2, 2), finite=False)
        _spd_where("target_R", self.target_R, self.target_seen)

    @property
    def n_worlds(self) -> int:
        """B."""
        return int(self.imu_acc.shape[0])

    @property
    def n_agents(self) -> int:
        """N."""
        return int(self.imu_acc.shape[1])

    @classmethod
    def blank(
        cls,
        t: float,
        n_worlds: int,
        n_agents: int,
        goal_L: ArrayLike | None = None,
        **fields: Any,
    ) -> SensorFrame:
        """A frame with nothing sensed, to fill in: no UVDAR rows, no messages, zero IMU,
        VIO failed, the target not seen. ``goal_L`` broadcasts to (B, N, 2) (default NaN:
        the goal is the target). Other keyword arguments replace fields."""
        B = check_int("n_worlds", n_worlds, 1, INT32_MAX)
        N = check_int("n_agents", n_agents, 1, INT32_MAX)
        e_i = np.zeros(0, dtype=np.int32)
        nan2 = np.full((B, N, 2), np.nan)
        base: dict[str, Any] = {
            "t": t,
            "obs_world": e_i,
            "obs_observer": e_i,
            "obs_observed": e_i,
            "obs_t": np.zeros(0),
            "obs_z": np.zeros((0, 2)),
            "obs_R": np.zeros((0, 2, 2)),
            "imu_acc": np.zeros((B, N, 2)),
            "vio_p": nan2,
            "vio_v": nan2,
            "vio_a": nan2,
            "vio_count": np.zeros((B, N), dtype=np.int32),
            "vio_age_sum": np.zeros((B, N)),
            "vio_ok": np.zeros((B, N), dtype=bool),
            "comm_world": e_i,
            "comm_receiver": e_i,
            "comm_sender": e_i,
            "comm_t": np.zeros(0),
            "comm_v": np.zeros((0, 2)),
            "goal_L": nan2 if goal_L is None else _broadcast_goal(goal_L, (B, N, 2)),
            "target_z": nan2,
            "target_R": np.broadcast_to(np.eye(2), (B, N, 2, 2)).copy(),
            "target_seen": np.zeros((B, N), dtype=bool),
        }
        unknown = set(fields) - set(base)
        if unknown:
            raise KeyError(f"{sorted(unknown)[0]}: unknown SensorFrame field")
        base.update(fields)
        return cls(**base)


@dataclass
class StackOutput:
    """Commands and estimates of every agent after one control period (C3).

    Parameters
    ----------
    v_cmd : array (B, N, 2)
        Commanded velocity [m/s]: eq:control, speed- and acceleration-limited.
    heading_cmd : array (B, N)
        Commanded heading [rad] (keeps neighbours out of the UVDAR blind spot).
    p_est : array (B, N, 2)
        Fused self position in the agent's L (eq:fusion) [m].
    v_est : array (B, N, 2)
        Fused self velocity [m/s].
    lam : array (B, N)
        Fusion parameter lambda of eq:lambda.
    n_neighbours : int array (B, N)
        Size of the neighbourhood N the controller used.
    """

    v_cmd: NDArray[np.float64]
    heading_cmd: NDArray[np.float64]
    p_est: NDArray[np.float64]
    v_est: NDArray[np.float64]
    lam: NDArray[np.float64]
    n_neighbours: NDArray[np.int32]


@functools.cache
def _agent_bytes() -> int:
    """Bytes of one agent's state in the core (measured once on a 1 x 1 stack)."""
    one = _core.OnboardStack(1, 1, StackParams().to_core(), True, 1)
    return max(1, int(one.memory_bytes()))


class OnboardStack(BuiltFromParams[StackParams]):
    """The onboard stack of ``n_worlds x n_agents`` UAVs, stepped together in C++.

    Parameters
    ----------
    n_worlds, n_agents : int
        B and N, integers in [1, 2**31 - 1] (the core's ``int``); the agents' state,
        ``B * N`` times that of one agent, must also fit in the machine's physical memory.
    params : StackParams, optional
        Parameters of every component (default ``StackParams()``).
    comm : bool
        Velocities are communicated: messages update the bank and Algorithm 1 is not run.
    threads : int
        Worker threads, in [1, 2**31 - 1] (the core uses at most one per 8 agents: a
        thread start costs about as much as stepping a few agents), over contiguous agent
        ranges; results are bit-identical for any thread count. The GIL is released during
        the step.
    """

    def __init__(
        self,
        n_worlds: int,
        n_agents: int,
        params: StackParams | None = None,
        comm: bool = True,
        threads: int = 1,
    ) -> None:
        self.n_worlds = check_int("n_worlds", n_worlds, 1, INT32_MAX)
        self.n_agents = check_int("n_agents", n_agents, 1, INT32_MAX)
        core_params = self._take_params(params, StackParams).to_core()
        self.comm = check_bool("comm", comm)
        th = check_int("threads", threads, 1, INT32_MAX)
        check_allocation(
            "n_agents",
            self.n_worlds * self.n_agents * _agent_bytes(),
            f"the state of {self.n_worlds} x {self.n_agents} agents",
        )
        self._stack = _core.OnboardStack(self.n_worlds, self.n_agents, core_params, self.comm, th)

    @property
    def threads(self) -> int:
        """Number of worker threads."""
        return int(self._stack.threads)

    @threads.setter
    def threads(self, value: int) -> None:
        self._stack.threads = check_int("threads", value, 1, INT32_MAX)

    @property
    def time(self) -> float:
        """End of the last period stepped [s] (0 before the first step)."""
        return float(self._stack.time)

    def step(self, frame: SensorFrame) -> StackOutput:
        """Step every agent through one control period ending at ``frame.t``.

        The frame must match ``(n_worlds, n_agents)`` and ``frame.t`` must be later than
        the previous step's. On a ValueError the state is unchanged.
        """
        if not isinstance(frame, SensorFrame):
            raise ValueError(f"frame: must be a SensorFrame, got {type(frame).__name__}")
        try:
            d = self._core_step(frame)
        except (TypeError, AttributeError):
            # A field reassigned after construction with a value the core does not take as it
            # is (a string, None, a list, an array of another dtype or layout): the core
            # converts nothing, since a cast would turn a list of 0.5 into True, and pybind11
            # would answer with its signature dump. Convert and check the fields again as the
            # constructor does (a ValueError naming the field, or a frame the core takes); on
            # this failure path only, so a valid frame costs nothing more.
            fields = {f.name: getattr(frame, f.name) for f in dataclasses.fields(SensorFrame)}
            try:
                checked = SensorFrame(**fields)
            except ValueError as bad:
                raise bad from None
            d = self._core_step(checked)
        # Outside the try: only a call the core refused before stepping is retried.
        return StackOutput(**d)

    def _core_step(self, frame: SensorFrame) -> dict[str, Any]:
        if (frame.n_worlds, frame.n_agents) != (self.n_worlds, self.n_agents):
            raise ValueError(
                f"imu_acc: frame is for {frame.n_worlds} worlds x {frame.n_agents} agents, "
                f"the stack has {self.n_worlds} x {self.n_agents}"
            )
        d = self._stack.step(
            frame.t,
            frame.obs_world,
            frame.obs_observer,
            frame.obs_observed,
            frame.obs_t,
            frame.obs_z,
            frame.obs_R,
            frame.imu_acc,
            frame.vio_p,
            frame.vio_v,
            frame.vio_a,
            frame.vio_count,
            frame.vio_age_sum,
            frame.vio_ok,
            frame.comm_world,
            frame.comm_receiver,
            frame.comm_sender,
            frame.comm_t,
            frame.comm_v,
            frame.goal_L,
            frame.target_z,
            frame.target_R,
            frame.target_seen,
        )
        return d

    def total_tracks(self) -> int:
        """Live neighbour (and target) tracks summed over all agents."""
        return int(self._stack.total_tracks())

    def memory_bytes(self) -> int:
        """Bytes held by the stack's state: linear in agents + tracks + observations."""
        return int(self._stack.memory_bytes())

    def _agent(self, world: int, agent: int) -> tuple[int, int]:
        return (
            check_int("world", world, 0, self.n_worlds - 1),
            check_int("agent", agent, 0, self.n_agents - 1),
        )

    def track_ids(self, world: int, agent: int) -> list[int]:
        """Ids tracked by one agent's bank."""
        return list(self._stack.track_ids(*self._agent(world, agent)))

    def _track(self, world: int, agent: int, uav_id: int) -> tuple[int, int, int]:
        w, a = self._agent(world, agent)
        uid = int(as_int_array("uav_id", uav_id, ()))
        ids = self._stack.track_ids(w, a)
        if uid not in ids:  # as NeighbourBank: KeyError naming the key, not the core's IndexError
            raise KeyError(f"uav_id: no track for id {uid}; tracks are {list(ids)}")
        return w, a, uid

    def track_state(self, world: int, agent: int, uav_id: int) -> NDArray[np.float64]:
        """State [x y vx vy ax ay] (agent's L) of one track of one agent's bank, at the time
        of the last step (the bank is predicted to it)."""
        return np.asarray(self._stack.track_state(*self._track(world, agent, uav_id)))

    def track_covariance(self, world: int, agent: int, uav_id: int) -> NDArray[np.float64]:
        """Covariance (6, 6) of :meth:`track_state`, the same track at the same time: what
        ``log.tracks`` records for the neighbour-filter NEES (``SimLog.neighbour_nees``)."""
        return np.asarray(self._stack.track_covariance(*self._track(world, agent, uav_id)))

    def bank_stats(self, world: int, agent: int) -> BankStats:
        """Counters of one agent's neighbour bank since the start (or :meth:`reset`): updates,
        gated, late (velocity messages applied at their track's stamp), rejected, ..."""
        return BankStats(**self._stack.bank_stats(*self._agent(world, agent)))

    def mrse_state(self, world: int, agent: int) -> NDArray[np.float64]:
        """Enhanced MRSE state [x y vx vy ax ay] of one agent."""
        return np.asarray(self._stack.mrse_state(*self._agent(world, agent)))

    def reset(self) -> None:
        """Forget every agent's state (as freshly constructed)."""
        self._stack.reset()

    def __repr__(self) -> str:
        return (
            f"OnboardStack(n_worlds={self.n_worlds}, n_agents={self.n_agents}, "
            f"comm={self.comm}, threads={self.threads})"
        )
