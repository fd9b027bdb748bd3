"""Scenario configuration: dataclasses loaded from TOML, presets, overrides.

A scenario is one TOML file whose top-level keys are the fields of :class:`SimConfig`
and whose tables (``[dynamics]``, ``[uvdar]``, ``[vio]``, ...) are the nested parameter
dataclasses. Every key is optional (the dataclass defaults apply); an unknown key is a
:class:`KeyError` and an ill-typed or out-of-range value a :class:`ValueError`, both
naming the key (e.g. ``uvdar.rate_hz: must be > 0, got -1``). Presets are such files in
the package (``swarmfly/presets/*.toml``); ``swarmfly presets`` lists them.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .._validate import TIME_MAX, TOML_NONE, check_scalar, dataclass_from_dict
from ._common import (
    OWN_CHECK,
    check_bool,
    check_choice,
    check_positive_int,
    check_seed,
    check_table_types,
)
from .sensors import CommParams, ImuParams, TargetSensorParams, UvdarParams, VioParams
from .world import DynamicsParams, FormationParams, GoalParams

__all__ = [
    "LOG_BYTES_PER_AGENT",
    "MAX_PERIODS",
    "MEMORY_LIMIT",
    "MIN_STEP",
    "NAME_MAX",
    "LogParams",
    "MetricsParams",
    "SimConfig",
    "apply_overrides",
    "config_to_dict",
    "dumps_toml",
    "list_presets",
    "load_config",
    "n_logged",
    "preset_path",
]


#: Shortest integration step ``dt / dynamics.substeps`` (hence also the shortest control
#: period ``dt``) [s]: 0.1 ms, ten times finer than the ~1 kHz inner loop of a multirotor's
#: flight controller. The velocity response is exact per substep, so finer steps change
#: nothing but the cost (each substep is one pass over every UAV, and one gust draw).
MIN_STEP = 1e-4

#: Most control periods of one run, ``duration / dt``: 10^7, i.e. 10^6 s of flight at the
#: default 0.1 s period (over 500 battery flights of a ~30 min multirotor).
MAX_PERIODS = 10**7

#: Most memory one of a run's up-front estimated arrays may take [bytes]: 4 GiB (the log,
#: held in memory and saved as one ``.npz``; one period's gust draws,
#: ``substeps x B x N x 2`` doubles). Past it the run fails before it starts, naming the key.
MEMORY_LIMIT = 4 * 2**30

#: Longest scenario ``name`` (it is the stem of the saved log files, ``<name>-seed<k>``,
#: and file names are at most 255 bytes on common file systems).
NAME_MAX = 200

#: Bytes logged per agent and logged period: ``p, v, p_est, v_est, v_cmd`` (2 doubles
#: each), ``heading, heading_cmd, lam`` (doubles), ``n_neighbours, vio_count`` (int32) and
#: ``vio_ok`` (bool) of :class:`swarmfly.sim.SimLog` (a test checks it against a real log).
LOG_BYTES_PER_AGENT = 10 * 8 + 3 * 8 + 2 * 4 + 1


@dataclass
class MetricsParams:
    """How the run is scored (ground truth only).

    Attributes
    ----------
    v_desired : float or None
        v_D in eq:cvr [m/s] (> 0). Default None: the controller's own v_D, so CVR follows
        the controller when its speed is changed (``mode = "stack"``: ``stack.flocking.v_D``;
        ``mode = "perfect"``: ``control.v_D`` of the flocking law, ``control.v_flock`` of
        the Vasarhelyi baseline), 5 m/s (the paper's group speed) with the defaults. Set
        it to score against another speed; :attr:`SimConfig.cvr_v_desired` is the value
        used.
    collision_distance : float
        Two UAVs closer than this have collided [m]. Default 1 m.
    cvr_goal_distance : float
        Mean CVR is taken from t = 0 until the centroid first comes this close to the static
        goal [m], i.e. over the approach, not the hover at the goal. Default 20 m.
    lost_distance : float
        A UAV whose nearest neighbour is farther than this has been lost from the swarm
        [m]. Default 30 m (the UVDAR default range: beyond it, it sees nobody).
    """

    v_desired: float | None = None
    collision_distance: float = 1.0
    cvr_goal_distance: float = 20.0
    lost_distance: float = 30.0

    def __post_init__(self) -> None:
        if self.v_desired is not None:
            self.v_desired = check_scalar("metrics.v_desired", self.v_desired, positive=True)
        self.collision_distance = check_scalar(
            "metrics.collision_distance", self.collision_distance, positive=True
        )
        self.cvr_goal_distance = check_scalar(
            "metrics.cvr_goal_distance", self.cvr_goal_distance, nonnegative=True
        )
        self.lost_distance = check_scalar(
            "metrics.lost_distance", self.lost_distance, positive=True
        )


def check_file_stem(field: str, n: object) -> str:
    """A file-name stem of saved logs (``<stem>.npz``, ``.toml``, ``.parquet``): a non-empty
    str of at most ``NAME_MAX`` characters, without a path separator or NUL, not ``.`` or
    ``..`` (so the files land in the directory given, under that name). Raises ValueError
    naming ``field``."""
    if not isinstance(n, str):
        raise ValueError(f"{field}: must be a str (it names the saved log files), got {n!r}")
    bad = None
    if not n:
        bad = "must not be empty"
    elif len(n) > NAME_MAX:
        bad = f"must be at most {NAME_MAX} characters, got {len(n)}"
    elif "/" in n or "\\" in n:
        bad = "must not contain a path separator ('/' or '\\')"
    elif "\0" in n:
        bad = "must not contain a NUL character"
    elif n in (".", ".."):
        bad = "must not be '.' or '..'"
    if bad is not None:
        raise ValueError(f"{field}: {bad} (it names the saved log files), got {n!r}")
    return n


def n_logged(n_steps: int, every: int) -> int:
    """Number of logged periods of a run of ``n_steps`` periods with ``log.every = every``:
    the periods ``k = 0, every, 2 every, ...`` (0-based) and the last, ``k = n_steps - 1``."""
    return -(-n_steps // every) + (1 if (n_steps - 1) % every else 0)


@dataclass
class LogParams:
    """What the runner records.

    Attributes
    ----------
    enabled : bool
        Record arrays at all (off for benchmarks). Default true.
    every : int
        Record every k-th control period (periods 1, 1 + every, 1 + 2 every, ...) and always
        the last one, so the ``*_final`` metrics and the trajectory length end at the end of
        the run whatever ``every`` is. Default 1 (every period). The log's metrics are over
        the logged samples: with ``every > 1`` the time means (mean CVR, d_n, sigma_d, mean
        lambda, v_e) are means over the subsampled periods (the last one included), the
        extremes (min distance, min lambda) and collision onsets only see logged periods,
        and the trajectory length is the polyline from the start through the logged positions. The log's
        estimated size, ``n_logged(n_steps, every) x n_worlds x n_agents x
        LOG_BYTES_PER_AGENT`` (113 B), must stay within ``MEMORY_LIMIT`` (4 GiB) while
        ``enabled``.
    tracks : bool
        Also record the neighbour tracks of every agent's filter bank (state and, when the
        stack exposes it, as the packaged one does, covariance) beside the true relative states, every
        ``tracks_every`` periods, for the neighbour-filter NEES and ``SimLog.track_errors``:
        the log's arrays ``trk_t``, ``trk_world``, ``trk_agent``, ``trk_id``, ``trk_x``
        (the track's state), ``trk_P`` (its covariance), ``trk_true_rel`` (true relative
        position and velocity), ``trk_p_est`` and ``trk_v_est`` (the agent's own estimated
        position and velocity), one row per track and record. Needs a stack with
        ``track_ids``/``track_state``; slow (a Python loop over agents). Default false.
    tracks_every : int
        Period of the track records. Default 10 (1 Hz).
    """

    enabled: bool = True
    every: int = 1
    tracks: bool = False
    tracks_every: int = 10

    def __post_init__(self) -> None:
        self.enabled = check_bool("log.enabled", self.enabled)
        self.every = check_positive_int("log.every", self.every)
        self.tracks = check_bool("log.tracks", self.tracks)
        self.tracks_every = check_positive_int("log.tracks_every", self.tracks_every)


@dataclass
class SimConfig:
    """One scenario: worlds, swarm, sensors, stack and scoring.

    Attributes
    ----------
    name, description : str
        Labels. ``name`` is also the stem of the saved log files: non-empty, at most
        ``NAME_MAX`` (200) characters, no ``/``, ``\\`` or NUL, not ``.`` or ``..``.
    seed : int
        Default seed (the runner's ``seed`` argument overrides it), an integer in
        ``[0, 2**63 - 1]`` (NumPy integers too). Default 0.
    n_worlds : int
        B, independent worlds stepped together (>= 1). Default 1.
    n_agents : int
        N, UAVs per world (>= 1). Default 6 (the paper's swarm).
    duration : float
        Simulated time [s], a whole number of periods ``dt`` (to a relative 1e-9), at most
        the filters' ``TIME_MAX`` (1e10 s). Default 60 s.
        ``duration / dt`` is at most ``MAX_PERIODS`` (10^7) and the log it makes at most
        ``MEMORY_LIMIT`` (4 GiB, see ``log.every``).
    dt : float
        Control period [s]: one sensor frame and one stack step per period, at least
        ``MIN_STEP`` (0.1 ms) and ``dynamics.substeps`` times that. Default 0.1 s
        (UVDAR's 10 Hz).
    mode : str
        ``"stack"``: the onboard stack (:class:`swarmfly.stack.OnboardStack`) flies on
        simulated sensors; ``"perfect"``: the controller flies on true relative states
        (perfect sensing, no estimation).
    controller : str
        Perfect mode only: ``"flocking"`` (the paper's law) or ``"vasarhelyi"`` (baseline);
        with ``mode = "stack"`` it must stay ``"flocking"`` (the stack's law).
    threads : int
        Threads of the batched stack. Default 1.
    dynamics, formation, goal, uvdar, imu, vio, comm, target_sensor, metrics, log
        The nested parameter tables.
    stack : dict
        Keys of :class:`swarmfly.stack.StackParams`, checked when the configuration is
        built (unknown keys and bad values raise, naming e.g. ``stack.flocking.kp``), then
        completed with the defaults of every key (sub-tables included), so the table holds
        every value the stack uses. Stack mode only: with ``mode = "perfect"`` it must be
        empty.
    control : dict
        Perfect mode only (must be empty in stack mode): keys of the controller's params
        dataclass, checked when the configuration is built and completed with its
        defaults like ``stack``.

    Every value is checked when the configuration is built and again by :meth:`validate`
    (which :class:`swarmfly.sim.Simulation` calls, so fields changed in place are checked
    too); errors are ValueError/KeyError naming the dotted key.
    """

    name: str = "custom"
    description: str = ""
    seed: int = field(default=0, metadata={OWN_CHECK: True})  # check_seed, not int32
    n_worlds: int = 1
    n_agents: int = 6
    duration: float = 60.0
    dt: float = 0.1
    mode: str = "stack"
    controller: str = "flocking"
    threads: int = 1
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    formation: FormationParams = field(default_factory=FormationParams)
    goal: GoalParams = field(default_factory=GoalParams)
    uvdar: UvdarParams = field(default_factory=UvdarParams)
    imu: ImuParams = field(default_factory=ImuParams)
    vio: VioParams = field(default_factory=VioParams)
    comm: CommParams = field(default_factory=CommParams)
    target_sensor: TargetSensorParams = field(default_factory=TargetSensorParams)
    metrics: MetricsParams = field(default_factory=MetricsParams)
    log: LogParams = field(default_factory=LogParams)
    stack: dict[str, Any] = field(default_factory=dict)
    control: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name}: must be a string, got {getattr(self, name)!r}")
        self._check_name()
        self.seed = check_seed("seed", self.seed)
        self.n_worlds = check_positive_int("n_worlds", self.n_worlds)
        self.n_agents = check_positive_int("n_agents", self.n_agents)
        self.duration = check_scalar("duration", self.duration, positive=True)
        self.dt = check_scalar("dt", self.dt, positive=True)
        if self.dt < MIN_STEP:
            raise ValueError(
                f"dt: must be >= {MIN_STEP:g} s (MIN_STEP, finer than any onboard loop), "
                f"got {self.dt!r}"
            )
        if self.dt > self.duration:
            raise ValueError(f"dt: must be <= duration ({self.duration}), got {self.dt}")
        self.mode = check_choice("mode", self.mode, ("stack", "perfect"))
        self.controller = check_choice("controller", self.controller, ("flocking", "vasarhelyi"))
        self.threads = check_positive_int("threads", self.threads)
        for name in ("stack", "control"):
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"{name}: must be a table, got {getattr(self, name)!r}")
        nested = {f.name: f for f in dataclasses.fields(self)}
        for name in (
            "dynamics",
            "formation",
            "goal",
            "uvdar",
            "imu",
            "vio",
            "comm",
            "target_sensor",
            "metrics",
            "log",
        ):
            want = nested[name].default_factory
            if not isinstance(getattr(self, name), want):  # type: ignore[arg-type]
                raise ValueError(f"{name}: must be a table, got {getattr(self, name)!r}")
        # The budget first: a runaway dt or duration is named as such, not by a value the
        # stack would refuse at that period (stack.velocity.max_gap below dt).
        self._check_budget()
        self._check_mode_tables()

    def _check_name(self) -> None:
        """``name`` becomes the file-name stem of saved logs (``<name>-seed<k>.npz``): refuse
        what no file name can hold, before the run rather than at save time."""
        check_file_stem("name", self.name)

    def _check_mode_tables(self) -> None:
        """The tables the mode reads are checked now; those it never reads must be empty.

        The table the mode reads (``stack`` or ``control``) is then replaced by its every
        value, defaults filled in (as the other tables hold theirs), so that
        :meth:`to_toml` and a saved log's ``.toml`` spell out every key the run used."""
        if self.mode == "stack":
            if self.control:
                raise ValueError(
                    'control: only used when mode = "perfect" (the stack\'s controller '
                    "parameters are [stack.flocking])"
                )
            if self.controller != "flocking":
                raise ValueError(
                    f'controller: only used when mode = "perfect", got {self.controller!r} '
                    'with mode = "stack" (the stack flies the flocking law)'
                )
            try:
                from ..stack import StackParams
            except ImportError:  # a build without the stack: make_stack says so
                return
            check_table_types(StackParams, self.stack, "stack")
            full = config_to_dict(dataclass_from_dict(StackParams, self.stack, "stack"))
            if "nominal_period" not in self.stack:
                # Not spelled out: make_stack takes it from dt, the length of the first period
                # the runner steps (with dt = 0.01 the first command's acceleration limit had
                # assumed 0.1 s, 35.9 m/s^2 under a_max = 3). A value written here would stay
                # behind when a sweep or a re-run changes dt.
                full.pop("nominal_period", None)
            given = self.stack.get("velocity", {})
            if not (isinstance(given, Mapping) and "flocking" in given):
                # ignored by the stack (Algorithm 1 assumes its own [stack.flocking]):
                # spelling out its defaults would invite edits that change nothing
                full["velocity"].pop("flocking", None)
            self.stack = full
            self._check_stack_against_sensors()
        else:
            if self.stack:
                raise ValueError(
                    'stack: only used when mode = "stack" (perfect sensing reads '
                    "controller and [control])"
                )
            from .. import control

            cls = (
                control.FlockingParams
                if self.controller == "flocking"
                else control.VasarhelyiParams
            )
            check_table_types(cls, self.control, "control")
            self.control = config_to_dict(dataclass_from_dict(cls, self.control, "control"))

    def _check_stack_against_sensors(self) -> None:
        """Values each valid alone that the stack would refuse together, named by their
        keys at load (they had failed in the first period, naming a frame field)."""
        c_f = self.stack["fusion"]["max_features"]
        # The count never exceeds min(capacity, max_features): a ground that cannot fill
        # the tracker is fine with any max_features.
        reach = min(self.vio._texture()[0], self.vio.max_features)
        if reach > c_f:
            raise ValueError(
                f"vio.max_features: the VIO count reaches min(vio.capacity, vio.max_features) "
                f"= {reach:g}, which must be <= stack.fusion.max_features (C_f = {c_f:g}, the "
                "count eq:lambdat divides by; the stack refuses larger counts)"
            )
        vel = self.stack["velocity"]
        if (
            not self.comm.enabled
            and self.stack["velocity_estimator"]
            and 0 <= vel["self_id"] < self.n_agents
        ):
            raise ValueError(
                "stack.velocity.self_id: must not be an agent index in "
                f"[0, {self.n_agents}) (the tracks' ids), got {vel['self_id']}"
            )
        if not self.comm.enabled and self.stack["velocity_estimator"] and vel["max_gap"] < self.dt:
            raise ValueError(
                f"stack.velocity.max_gap: must be >= dt = {self.dt!r} s (the control period) "
                "when Algorithm 1 runs: over a longer gap eq:ve restarts every period, and a "
                "restarted estimate is not fused, so no track would ever be updated; got "
                f"{vel['max_gap']!r} (raise it, or fly with comm.enabled = true or "
                "stack.velocity_estimator = false)"
            )

    def _controller_params(self) -> Any:
        """The params dataclass of the controller the mode flies (``[stack.flocking]``, or
        ``[control]`` for the perfect-sensing law ``controller``)."""
        from .. import control

        if self.mode == "stack":
            table = self.stack.get("flocking", {})
            return dataclass_from_dict(control.FlockingParams, table, "stack.flocking")
        cls = control.FlockingParams if self.controller == "flocking" else control.VasarhelyiParams
        return dataclass_from_dict(cls, self.control, "control")

    @property
    def cvr_v_desired(self) -> float:
        """v_D of eq:cvr [m/s]: ``metrics.v_desired`` when set, else the controller's own
        speed (``stack.flocking.v_D``; in perfect mode ``control.v_D``, or
        ``control.v_flock`` for ``controller = "vasarhelyi"``). ValueError naming
        ``metrics.v_desired`` when that speed is 0 (CVR is a ratio to it)."""
        if self.metrics.v_desired is not None:
            return self.metrics.v_desired
        params = self._controller_params()
        if self.mode == "perfect" and self.controller == "vasarhelyi":
            key, v = "control.v_flock", params.v_flock
        else:
            key = "stack.flocking.v_D" if self.mode == "stack" else "control.v_D"
            v = params.v_D
        if not v > 0:
            raise ValueError(
                f"metrics.v_desired: unset, and the controller's speed {key} = {v!r} is not "
                "> 0 (CVR is the centroid speed over it); set metrics.v_desired"
            )
        return float(v)

    def _check_budget(self) -> None:
        """Refuse, before anything is allocated, runs whose step count or arrays are
        unreasonable (``MAX_PERIODS``, ``MIN_STEP``, ``MEMORY_LIMIT``)."""
        gib = 2.0**30
        periods = self.duration / self.dt
        if periods > MAX_PERIODS:
            raise ValueError(
                f"duration / dt: {periods:.3g} control periods, more than {MAX_PERIODS:g} "
                f"(MAX_PERIODS); shorten duration or raise dt"
            )
        # A run is a whole number of periods: duration 0.25 at dt 0.1 had flown 0.2 s (and
        # 0.26 s would fly 0.3 s) in silence. Relative 1e-9 absorbs the decimal rounding of
        # dt (60 / 0.1 = 599.99999999999994).
        n = max(1, round(periods))
        if abs(n * self.dt - self.duration) > 1e-9 * self.duration:
            raise ValueError(
                f"duration: must be a whole number of control periods dt = {self.dt:g} s, got "
                f"{self.duration:g} s = {periods:.6g} periods (use {n * self.dt:.6g} s)"
            )
        # The stack's stamps run to the last period's end: at most the filters' TIME_MAX.
        last = self.n_steps * self.dt
        if last > TIME_MAX:
            raise ValueError(
                f"duration: the last period ends at {last:.6g} s (duration / dt periods), "
                f"past the filters' 1e10 s (TIME_MAX); got duration = {self.duration:g}, "
                f"dt = {self.dt:g}"
            )
        dyn = self.dynamics
        if self.dt / dyn.substeps < MIN_STEP:
            raise ValueError(
                f"dynamics.substeps: must be <= dt / MIN_STEP = {int(self.dt / MIN_STEP)} "
                f"(substeps of at least {MIN_STEP:g} s), got {dyn.substeps}"
            )
        agents = self.n_worlds * self.n_agents
        if dyn.gust_sigma > 0 and dyn.substeps * agents * 16 > MEMORY_LIMIT:
            raise ValueError(
                f"dynamics.substeps: one period's gust draws (substeps x n_worlds x n_agents "
                f"x 2 doubles) would take {dyn.substeps * agents * 16 / gib:.3g} GiB, more "
                f"than the {MEMORY_LIMIT / gib:g} GiB limit"
            )
        if self.log.enabled:
            n_log = n_logged(self.n_steps, self.log.every)
            size = n_log * (agents * LOG_BYTES_PER_AGENT + self.n_worlds * 16 + 16)
            if size > MEMORY_LIMIT:
                raise ValueError(
                    f"log: {n_log} logged periods (duration / dt / log.every) x "
                    f"n_worlds {self.n_worlds} x n_agents {self.n_agents} would take "
                    f"{size / gib:.3g} GiB, more than the {MEMORY_LIMIT / gib:g} GiB limit; "
                    "raise dt or log.every, shorten duration, or set log.enabled = false"
                )

    def validate(self) -> SimConfig:
        """Check every value again, nested tables included (after fields were changed in
        place), with the same checks as construction; returns ``self``."""
        _revalidate(self)
        return self

    @property
    def n_steps(self) -> int:
        """Number of control periods, ``duration / dt`` (a whole number, checked at load)."""
        return max(1, round(self.duration / self.dt))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimConfig:
        """Build from a mapping (a parsed TOML document); unknown keys raise KeyError."""
        check_table_types(cls, data)
        return dataclass_from_dict(cls, data)

    @classmethod
    def from_toml(cls, path: str | Path) -> SimConfig:
        """Read a scenario file."""
        return cls.from_dict(_read_toml(path))

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict of every value (round-trips through :meth:`from_dict`)."""
        return config_to_dict(self)

    def to_toml(self) -> str:
        """The full configuration as a TOML document (every default spelled out, the
        ``[stack]`` or ``[control]`` table the mode reads included; the other stays empty).
        :meth:`from_dict` of the parsed document gives an equal configuration."""
        return dumps_toml(self.to_dict())


def _revalidate(obj: Any) -> None:
    """Run ``__post_init__`` again on a dataclass and, first, on its nested dataclasses."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            _revalidate(v)
    post = getattr(obj, "__post_init__", None)
    if post is not None:
        post()


def _read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; errors (bad TOML, not UTF-8) are ValueErrors naming the file."""
    with open(path, "rb") as f:
        try:
            return tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from None
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not UTF-8 text, as TOML must be ({exc})") from None


def _field_to_dict(obj: Any, f: dataclasses.Field[Any]) -> Any:
    """One field of a dataclass as config_to_dict writes it: a None with a TOML spelling
    (``TOML_NONE`` metadata, e.g. a gate's 1 = off) as that spelling, so it survives a
    TOML file."""
    v = getattr(obj, f.name)
    if v is None and TOML_NONE in f.metadata:
        return f.metadata[TOML_NONE]
    return config_to_dict(v)


def config_to_dict(obj: Any) -> Any:
    """Recursively turn dataclasses (and tuples) into dicts and lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _field_to_dict(obj, f) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [config_to_dict(x) for x in obj]
    if isinstance(obj, np.ndarray):
        return config_to_dict(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: config_to_dict(v) for k, v in obj.items()}
    return obj


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (a --grid value of a table key)
        items = (f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items())
        return "{" + ", ".join(items) + "}"
    raise ValueError(f"cannot write {v!r} to TOML")


def _toml_key(k: Any) -> str:
    """A bare key when TOML allows one, else a quoted one."""
    s = str(k)
    return s if s and all(c.isascii() and (c.isalnum() or c in "_-") for c in s) else _toml_value(s)


def dumps_toml(data: dict[str, Any], prefix: str = "") -> str:
    """Minimal TOML writer for nested dicts of scalars, strings and lists (None is skipped)."""
    lines: list[str] = []
    tables: list[tuple[str, dict[str, Any]]] = []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(lines)
    for k, v in tables:
        name = f"{prefix}.{k}" if prefix else k
        body = dumps_toml(v, name)
        out += ("\n\n" if out else "") + f"[{name}]" + ("\n" + body if body else "")
    return out + ("\n" if not prefix else "")


_PRESETS = "swarmfly.presets"


def list_presets() -> dict[str, str]:
    """Names of the packaged presets and their descriptions."""
    out = {}
    for entry in sorted(resources.files(_PRESETS).iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name[:-5]] = str(data.get("description", ""))
    return out


def preset_path(name: str) -> Path:
    """Path of a packaged preset file."""
    entry = resources.files(_PRESETS) / f"{name}.toml"
    if not entry.is_file():
        raise KeyError(f"preset {name!r}: unknown; known presets are {sorted(list_presets())}")
    return Path(str(entry))


def _set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    cur = data
    for k in keys[:-1]:
        nxt = cur.setdefault(k, {})
        if not isinstance(nxt, dict):
            raise KeyError(f"{dotted}: {k} is not a table")
        cur = nxt
    cur[keys[-1]] = value


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """Return ``data`` with dotted-key overrides applied (``{"comm.enabled": True}``)."""
    import copy

    if not isinstance(data, dict):
        raise ValueError(f"data: must be a dict (a parsed scenario), got {type(data).__name__}")
    if overrides is None:
        overrides = {}
    if not isinstance(overrides, Mapping):
        raise ValueError(
            f"overrides: must be a mapping of dotted keys to values, got {type(overrides).__name__}"
        )
    for k in overrides:
        if not isinstance(k, str) or not k:
            raise ValueError(f"overrides: keys must be non-empty str, got {k!r}")
        if not all(part.strip() for part in k.split(".")):
            # "." or "a..b" would look up an empty key and report "": unknown key
            raise KeyError(f"{k}: a dotted key with an empty part (expected e.g. comm.enabled)")
    out = copy.deepcopy(data)
    for k, v in overrides.items():
        _set_path(out, k, v)
    return out


def check_source(name: str, source: Any) -> None:
    """Refuse a scenario ``source`` that is neither a preset name, a path nor a dict (it
    would be looked up as a preset called ``str(source)``); the ValueError names ``name``."""
    if not isinstance(source, (str, os.PathLike, dict)):
        raise ValueError(
            f"{name}: must be a preset name, a path to a TOML file or a dict, "
            f"got {type(source).__name__}"
        )


def load_config(
    source: str | Path | dict[str, Any], overrides: dict[str, Any] | None = None
) -> SimConfig:
    """Load a scenario: a preset name, a path to a TOML file, or a dict; then apply overrides.

    Parameters
    ----------
    source : str, Path or dict
        ``"paper-static-goal"`` (a packaged preset), ``"my.toml"`` (a file) or a mapping.
    overrides : dict, optional
        Dotted keys to set, e.g. ``{"comm.enabled": True, "n_worlds": 4}``.
    """
    check_source("source", source)
    if isinstance(source, dict):
        data = source
    else:
        s = str(source)
        path = Path(s)
        if s.endswith(".toml") or path.exists():
            if not path.is_file():
                raise ValueError(f"{s}: no such scenario file")
        else:
            path = preset_path(s)
        data = _read_toml(path)
    return SimConfig.from_dict(apply_overrides(data, overrides))
