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
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import tomllib

from .._validate import check_scalar, dataclass_from_dict
from ._common import check_bool, check_choice, check_positive_int
from .sensors import CommParams, ImuParams, TargetSensorParams, UvdarParams, VioParams
from .world import DynamicsParams, FormationParams, GoalParams

__all__ = [
    "LogParams",
    "MetricsParams",
    "SimConfig",
    "apply_overrides",
    "config_to_dict",
    "dumps_toml",
    "list_presets",
    "load_config",
    "preset_path",
]


@dataclass
class MetricsParams:
    """How the run is scored (ground truth only).

    Attributes
    ----------
    v_desired : float
        v_D in eq:cvr [m/s]. Default 5 m/s (the paper's group speed). Keep it equal to the
        controller's v_D.
    collision_distance : float
        Two UAVs closer than this have collided [m]. Default 1 m.
    cvr_goal_distance : float
        Mean CVR is taken from t = 0 until the centroid first comes this close to the static
        goal [m], i.e. over the approach, not the hover at the goal. Default 20 m.
    lost_distance : float
        A UAV whose nearest neighbour is farther than this has been lost from the swarm
        [m]. Default 30 m (the UVDAR default range: beyond it, it sees nobody).
    """

    v_desired: float = 5.0
    collision_distance: float = 1.0
    cvr_goal_distance: float = 20.0
    lost_distance: float = 30.0

    def __post_init__(self) -> None:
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


@dataclass
class LogParams:
    """What the runner records.

    Attributes
    ----------
    enabled : bool
        Record arrays at all (off for benchmarks). Default true.
    every : int
        Record every k-th control period. Default 1.
    tracks : bool
        Also record the neighbour tracks of every agent's filter bank (state and, when the
        stack exposes it, covariance) beside the true relative states, every
        ``tracks_every`` periods, for the neighbour-filter NEES. Needs a stack with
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
        Labels.
    seed : int
        Default seed (the runner's ``seed`` argument overrides it). Default 0.
    n_worlds : int
        B, independent worlds stepped together (>= 1). Default 1.
    n_agents : int
        N, UAVs per world (>= 1). Default 6 (the paper's swarm).
    duration : float
        Simulated time [s]. Default 60 s.
    dt : float
        Control period [s]: one sensor frame and one stack step per period. Default 0.1 s
        (UVDAR's 10 Hz).
    mode : str
        ``"stack"``: the onboard stack (:class:`swarmfly.stack.OnboardStack`) flies on
        simulated sensors; ``"perfect"``: the controller flies on true relative states
        (perfect sensing, no estimation).
    controller : str
        Perfect mode only: ``"flocking"`` (the paper's law) or ``"vasarhelyi"`` (baseline).
    threads : int
        Threads of the batched stack. Default 1.
    dynamics, formation, goal, uvdar, imu, vio, comm, target_sensor, metrics, log
        The nested parameter tables.
    stack : dict
        Keys of :class:`swarmfly.stack.StackParams` (passed through, validated there).
    control : dict
        Perfect mode: keys of the controller's params dataclass.
    """

    name: str = "custom"
    description: str = ""
    seed: int = 0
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
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        self.n_worlds = check_positive_int("n_worlds", self.n_worlds)
        self.n_agents = check_positive_int("n_agents", self.n_agents)
        self.duration = check_scalar("duration", self.duration, positive=True)
        self.dt = check_scalar("dt", self.dt, positive=True)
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
            want = nested[name].default_factory  # type: ignore[misc]
            if not isinstance(getattr(self, name), want):  # type: ignore[arg-type]
                raise ValueError(f"{name}: must be a table, got {getattr(self, name)!r}")

    @property
    def n_steps(self) -> int:
        """Number of control periods, ``round(duration / dt)``."""
        return max(1, round(self.duration / self.dt))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimConfig:
        """Build from a mapping (a parsed TOML document); unknown keys raise KeyError."""
        return dataclass_from_dict(cls, data)

    @classmethod
    def from_toml(cls, path: str | Path) -> SimConfig:
        """Read a scenario file."""
        with open(path, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as exc:
                raise ValueError(f"{path}: not valid TOML ({exc})") from None
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict of every value (round-trips through :meth:`from_dict`)."""
        return config_to_dict(self)

    def to_toml(self) -> str:
        """The full configuration as a TOML document (every default spelled out)."""
        return dumps_toml(self.to_dict())


def config_to_dict(obj: Any) -> Any:
    """Recursively turn dataclasses (and tuples) into dicts and lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: config_to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [config_to_dict(x) for x in obj]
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
    raise ValueError(f"cannot write {v!r} to TOML")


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


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    """Return ``data`` with dotted-key overrides applied (``{"comm.enabled": True}``)."""
    import copy

    out = copy.deepcopy(data)
    for k, v in (overrides or {}).items():
        _set_path(out, k, v)
    return out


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
        with open(path, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as exc:
                raise ValueError(f"{path}: not valid TOML ({exc})") from None
    return SimConfig.from_dict(apply_overrides(data, overrides))
