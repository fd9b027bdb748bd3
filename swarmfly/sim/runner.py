"""Closed-loop runner: world truth -> sensors -> onboard stack -> commands -> world.

Order of events in control period k = 1, 2, ... (``t_k = k dt``), Python side:

0. **Act**: the world integrates ``(t_{k-1}, t_k]`` under the velocity and heading the stack
   commanded at ``t_{k-1}`` (hover and keep heading in the first period).
1. **Sense** over ``(t_k - dt, t_k]`` from the truth: UVDAR samples at each observer's
   own 10 Hz instants (random phase per UAV) with positions and headings interpolated
   inside the period, stamped with the sample time; IMU mean acceleration over the period;
   one VIO tracker frame; communication messages sent in the period (payload: the
   sender's own velocity estimate from the stack's previous output, stamped ``t_{k-1}``)
   that have arrived by ``t_k``; the static goal in each frame L, or the target's measured relative position.
2. **Stack**: one :class:`~swarmfly.sim.frames.SensorFrame` stamped ``t_k`` for all B x N
   agents -> ``stack.step`` -> :class:`~swarmfly.sim.frames.StackOutput`.
3. **Log** truth at ``t_k`` beside the stack's estimates and commands at ``t_k``.

The first frame is stamped ``t_1 = dt`` (the stack requires strictly increasing stamps).
Randomness: one :class:`numpy.random.SeedSequence` per run seed, spawned into independent
streams for the world (NumPy) and for the UVDAR, its sampling phases, IMU, VIO, comm and
target sensor (each a uint64 seed of one xoshiro256++ stream of the C++ sensor suite,
``cpp/src/sensors.cpp``), so the same seed gives bit-identical logs. The NumPy classes of
:mod:`swarmfly.sim.sensors` are the reference models of that suite.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _core
from .. import metrics as M
from .._validate import dataclass_from_dict
from ._common import check_bool, check_seed
from .config import SimConfig, check_file_stem, check_source, load_config, n_logged
from .frames import SensorFrame, StackLike
from .sensors import core_params
from .world import World

__all__ = ["SimLog", "Simulation", "make_stack", "run"]

_LOG_AGENT = {
    "p": 2,
    "v": 2,
    "heading": 0,
    "p_est": 2,
    "v_est": 2,
    "v_cmd": 2,
    "heading_cmd": 0,
    "lam": 0,
    "n_neighbours": 0,
    "vio_count": 0,
    "vio_ok": 0,
}


def stack_params(cls: type, table: dict[str, Any]) -> Any:
    """``StackParams`` from the ``[stack]`` table; its sub-tables ``[stack.flocking]``,
    ``[stack.mrse]``, ``[stack.fusion]``, ... become the components' params dataclasses the
    fields' types name (unknown keys raise KeyError naming e.g. ``stack.flocking.kp``)."""
    return dataclass_from_dict(cls, table, "stack")


def make_stack(config: SimConfig, world: World | None = None) -> StackLike:
    """The stack the configuration asks for.

    ``mode = "stack"``: :class:`swarmfly.stack.OnboardStack` with ``StackParams`` built
    from the ``[stack]`` table. ``mode = "perfect"``: :class:`swarmfly.sim.perfect.PerfectSensing`
    on ``world`` (the controller reads true relative states).
    """
    if not isinstance(config, SimConfig):
        raise ValueError(f"config: must be a SimConfig, got {type(config).__name__}")
    if world is not None and not isinstance(world, World):
        raise ValueError(f"world: must be a swarmfly.sim.World or None, got {type(world).__name__}")
    if config.mode == "perfect":
        if world is None:
            raise ValueError("mode: 'perfect' needs the world")
        from .perfect import PerfectSensing

        return PerfectSensing(world, config)
    try:
        from ..stack import OnboardStack, StackParams
    except ImportError as exc:
        raise RuntimeError(
            "mode = 'stack' needs swarmfly.stack.OnboardStack, which is not available in "
            f"this build ({exc}); pass stack= or use mode = 'perfect'"
        ) from None
    params = stack_params(StackParams, config.stack)
    if "nominal_period" not in config.stack:  # the first period is dt long (config.py)
        params = dataclasses.replace(params, nominal_period=config.dt)
    return OnboardStack(
        config.n_worlds, config.n_agents, params, comm=config.comm.enabled, threads=config.threads
    )


class Simulation:
    """B worlds x N UAVs with their sensors and a stack, stepped in closed loop.

    Parameters
    ----------
    config : SimConfig
        The scenario; checked again here (:meth:`SimConfig.validate`), so fields changed
        after construction raise naming the key.
    seed : int, optional
        Run seed, an integer in ``[0, 2**63 - 1]`` (default ``config.seed``).
    stack : object with ``step(frame) -> StackOutput``, optional
        Default :func:`make_stack`.
    validate_frames : bool
        Build each :class:`SensorFrame` through its validating constructor. Default False:
        the frames come from the C++ sensor suite, built to the contract (and the C++ stack
        checks the values it reads); the Python checks cost ~3x the rest of a 6-UAV period
        (``benchmarks/bench_sim.py``, section 1). True is for debugging a changed sensor
        model; a test runs the flagship scenario both ways and finds identical logs.
    """

    def __init__(
        self,
        config: SimConfig,
        seed: int | None = None,
        stack: StackLike | None = None,
        validate_frames: bool = False,
    ) -> None:
        if not isinstance(config, SimConfig):
            raise ValueError(f"config: must be a SimConfig, got {type(config).__name__}")
        self.config = config.validate()
        self.validate_frames = check_bool("validate_frames", validate_frames)
        self.seed = config.seed if seed is None else check_seed("seed", seed)
        ss_world, ss_uvdar, ss_imu, ss_vio, ss_comm, ss_target, ss_phase = np.random.SeedSequence(
            self.seed
        ).spawn(7)
        B, N = config.n_worlds, config.n_agents
        self.world = World(
            B, N, config.dynamics, config.formation, config.goal, np.random.default_rng(ss_world)
        )
        seeds = [
            int(x.generate_state(1, np.uint64)[0])
            for x in (ss_uvdar, ss_phase, ss_imu, ss_vio, ss_comm, ss_target)
        ]
        #: every agent's sensors (C++): UVDAR, IMU, VIO, comm and target sensor
        self.sensors = _core.SensorSuite(
            B,
            N,
            core_params(
                config.uvdar,
                config.imu,
                config.vio,
                config.comm,
                config.target_sensor,
                config.dynamics.v_max,
            ),
            seeds,
        )
        if stack is not None and not callable(getattr(stack, "step", None)):
            # else the first period fails with an AttributeError from inside run()
            raise ValueError(
                f"stack: must have a step(frame) -> StackOutput method, got {type(stack).__name__}"
            )
        self.stack = make_stack(config, self.world) if stack is None else stack
        self.k = 0
        self._v_est = np.zeros((B, N, 2))
        self._v_cmd = np.zeros((B, N, 2))  # hover during the first period
        self._heading_cmd = np.full((B, N), np.nan)  # keep the initial heading
        self.last_output: Any = None
        self.n_obs_total = 0
        #: False for stacks that read truth themselves (perfect sensing): no sensor simulation
        self.needs_frame = bool(getattr(self.stack, "needs_frame", True))
        if not self.needs_frame and getattr(self.stack, "world", self.world) is not self.world:
            # it would fly on another world's (frozen) truth while this one moves
            raise ValueError(
                "stack: reads the truth of a world that is not this Simulation's (its .world); "
                "use mode = 'perfect', which builds it on simulation.world"
            )
        #: wall-clock seconds spent in sensing, in the stack and in the world dynamics
        self.timing = {"sense": 0.0, "stack": 0.0, "world": 0.0}

    # ------------------------------------------------------------------ sensing
    def sense(self) -> Any:
        """Build the :class:`SensorFrame` of the current period (ending at ``world.t``)."""
        w_ = self.world
        t = w_.t
        fields = self.sensors.sense(
            t - self.config.dt,
            t,
            w_.p,
            w_.p_prev,
            w_.v,
            w_.heading,
            w_.heading_prev,
            w_.acc_mean,
            self._v_est,
            w_.target_p if w_.is_target else None,
        )
        self.n_obs_total += fields["obs_world"].shape[0]
        fields["t"] = float(t)
        fields["goal_L"] = w_.goal_local()
        if self.validate_frames:
            return SensorFrame(**fields)
        # The fields above are built to the contract's dtypes and shapes; skipping the
        # frame's own (per-row) checks saves about half of the Python time per period.
        frame = SensorFrame.__new__(SensorFrame)
        frame.__dict__.update(fields)
        return frame

    def _check_output(self, out: Any) -> None:
        B, N = self.config.n_worlds, self.config.n_agents
        for name, shape in (
            ("v_cmd", (B, N, 2)),
            ("heading_cmd", (B, N)),
            ("p_est", (B, N, 2)),
            ("v_est", (B, N, 2)),
            ("lam", (B, N)),
            ("n_neighbours", (B, N)),
        ):
            arr = getattr(out, name, None)
            got = getattr(arr, "shape", None)
            if got != shape:
                raise ValueError(f"stack output {name}: must have shape {shape}, got {got}")
            dtype = getattr(arr, "dtype", None)
            if not isinstance(dtype, np.dtype):
                dtype = np.asarray(arr).dtype
            if dtype.kind not in ("f", "i", "u", "b"):  # strings or objects: no number to log
                raise ValueError(f"stack output {name}: must be a numeric array, got {dtype}")
        # A count of neighbours is a whole number >= 0 (NaN had been logged as -2**31,
        # -7 and 2.7 as given and as 2).
        nn = np.asarray(out.n_neighbours)
        # Every period: the core's own int32 counts take one reduction, others the full test.
        if nn.dtype != np.int32 or nn.min() < 0:
            whole = (nn == np.round(nn)) if nn.dtype.kind == "f" else True
            ok = whole & (nn >= 0) & (nn <= 2**31 - 1)  # logged as int32 (NaN compares False)
            if not np.all(ok):
                raise ValueError(
                    "stack output n_neighbours: must be whole numbers in [0, 2**31 - 1]"
                )
        if not np.isfinite(out.v_cmd).all():
            b, n, _ = np.argwhere(~np.isfinite(out.v_cmd))[0]
            raise ValueError(
                f"stack output v_cmd: not finite for world {b} agent {n} at t = {self.world.t:.2f} s"
            )

    def step(self) -> Any:
        """One control period ``(t_{k-1}, t_k]``: act on the last command, sense, stack step.

        Returns ``(frame, output)`` (``frame`` is None for a stack with ``needs_frame = False``).
        """
        t0 = time.perf_counter()
        self.world.step(self._v_cmd, self._heading_cmd, self.config.dt)
        t1 = time.perf_counter()
        frame = self.sense() if self.needs_frame else None
        t2 = time.perf_counter()
        out = self.stack.step(frame)
        t3 = time.perf_counter()
        self._check_output(out)
        self.last_output = out
        self._v_est = np.asarray(out.v_est, dtype=float)
        self._v_cmd = np.asarray(out.v_cmd, dtype=float)
        self._heading_cmd = np.asarray(out.heading_cmd, dtype=float)
        tm = self.timing
        tm["world"] += t1 - t0
        tm["sense"] += t2 - t1
        tm["stack"] += t3 - t2
        self.k += 1
        return frame, out

    def _track_rows(self, out: Any) -> list[tuple[Any, ...]]:
        """One row per live neighbour track: (t, world, agent, id, state, P or None,
        true relative position and velocity, the agent's own estimated position and
        velocity)."""
        st = self.stack
        if not hasattr(st, "track_ids") or not hasattr(st, "track_state"):
            raise ValueError("log.tracks: the stack has no track_ids/track_state to record")
        cov_fn = getattr(st, "track_covariance", None)
        w_ = self.world
        rows = []
        for b in range(w_.n_worlds):
            for i in range(w_.n_agents):
                for j in st.track_ids(b, i):
                    if not 0 <= j < w_.n_agents or j == i:
                        continue  # the target's track or a foreign id
                    x = np.asarray(st.track_state(b, i, j), dtype=float)
                    P = None if cov_fn is None else np.asarray(cov_fn(b, i, j), dtype=float)
                    rel = np.concatenate([w_.p[b, j] - w_.p[b, i], w_.v[b, j] - w_.v[b, i]])
                    rows.append(
                        (w_.t, b, i, j, x, P, rel, np.asarray(out.p_est[b, i]),
                         np.asarray(out.v_est[b, i]))
                    )  # fmt: skip
        return rows

    # ------------------------------------------------------------------ running
    def run(self, progress: bool = False, desc: str | None = None) -> SimLog:
        """Run ``config.n_steps`` periods; return the log (empty arrays when logging is off)."""
        from .._progress import tqdm

        progress = check_bool("progress", progress)
        cfg = self.config
        B, N = cfg.n_worlds, cfg.n_agents
        T = cfg.n_steps
        every = cfg.log.every
        n_log = n_logged(T, every) if cfg.log.enabled else 0
        arrays: dict[str, NDArray[Any]] = {"t": np.zeros(n_log)}
        for name, d in _LOG_AGENT.items():
            shape = (B, n_log, N) + ((d,) if d else ())
            dtype = (
                np.int32
                if name in ("n_neighbours", "vio_count")
                else (bool if name == "vio_ok" else np.float64)
            )
            arrays[name] = np.zeros(shape, dtype=dtype)
        arrays["target_p"] = np.zeros((B, n_log, 2))
        arrays["n_obs"] = np.zeros(n_log, dtype=np.int64)
        t0 = time.perf_counter()
        bar = tqdm(
            range(T),
            desc=desc or cfg.name,
            disable=not progress,
            unit="period",
            leave=False,
            mininterval=0.5,
        )
        tracks: list[tuple[Any, ...]] = []
        for k in bar:
            frame, out = self.step()
            if cfg.log.tracks and k % cfg.log.tracks_every == 0:
                tracks.extend(self._track_rows(out))
            if cfg.log.enabled and (k % every == 0 or k == T - 1):
                r = -(-k // every)  # row of period k; the last period is always the last row
                w_ = self.world
                arrays["t"][r] = w_.t
                arrays["p"][:, r] = w_.p
                arrays["v"][:, r] = w_.v
                arrays["heading"][:, r] = w_.heading
                arrays["target_p"][:, r] = w_.target_p
                for name in ("p_est", "v_est", "v_cmd", "heading_cmd", "lam", "n_neighbours"):
                    arrays[name][:, r] = getattr(out, name)
                if frame is not None:
                    arrays["vio_count"][:, r] = frame.vio_count
                    arrays["vio_ok"][:, r] = frame.vio_ok
                    arrays["n_obs"][r] = frame.obs_world.shape[0]
        wall = time.perf_counter() - t0
        if cfg.log.tracks:
            arrays.update(_pack_tracks(tracks))
        arrays["start"] = self.world.start.copy()
        arrays["goal"] = self.world.goal.copy()
        return SimLog(config=cfg, seed=self.seed, arrays=arrays, wall_time=wall, n_steps=T)


@dataclass
class SimLog:
    """The arrays of one run and the configuration that produced them.

    ``arrays`` holds (B worlds, T logged periods, N agents; every ``log.every``-th period
    and always the last, see :class:`~swarmfly.sim.config.LogParams`): ``t (T,)``; truth ``p, v
    (B,T,N,2)``, ``heading (B,T,N)``, ``target_p (B,T,2)``; stack ``p_est, v_est`` (frame L),
    ``v_cmd (B,T,N,2)``, ``heading_cmd, lam (B,T,N)``, ``n_neighbours (B,T,N) int32``; sensors
    ``vio_count (B,T,N) int32``, ``vio_ok (B,T,N) bool``, ``n_obs (T,)``; ``start (B,N,2)``
    (origins of the frames L), ``goal (B,2)``.
    """

    config: SimConfig
    seed: int
    arrays: dict[str, NDArray[Any]]
    wall_time: float = 0.0
    n_steps: int = 0
    _metrics: dict[str, NDArray[Any]] | None = field(default=None, repr=False)

    def __getitem__(self, key: str) -> NDArray[Any]:
        """One logged array by name; a KeyError lists the names there are."""
        try:
            return self.arrays[key]
        except KeyError:
            raise KeyError(
                f"{key!r}: no such array in the log; it has {sorted(self.arrays)}"
            ) from None

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second; NaN when the wall time is unknown (a log
        read by :meth:`load`: files keep no wall time, so a re-run's are identical)."""
        if not self.wall_time > 0.0:
            return float("nan")
        return self.n_steps * self.config.dt / self.wall_time

    def cvr_mask(self) -> NDArray[np.bool_]:
        """Samples counted in the mean CVR, ``(B, T)``: before the centroid first comes within
        ``metrics.cvr_goal_distance`` of a static goal (all samples for a target)."""
        a = self.arrays
        self._check_logged()
        pc = a["p"].mean(axis=2)
        B, T = pc.shape[:2]
        if self.config.goal.kind != "static":
            return np.ones((B, T), dtype=bool)
        dist = np.hypot(*(pc - a["goal"][:, None, :]).transpose(2, 0, 1))
        near = dist <= self.config.metrics.cvr_goal_distance
        first = np.where(near.any(axis=1), near.argmax(axis=1), T)
        m = np.arange(T)[None, :] < first[:, None]
        m[:, 0] = True
        return m

    def _check_logged(self) -> None:
        if self.arrays["t"].shape[0] == 0:
            raise ValueError("log: logging was disabled for this run, no metrics")

    def metrics(self) -> dict[str, NDArray[Any]]:
        """Per-world metrics ``(B,)`` (see :mod:`swarmfly.metrics`), cached."""
        if self._metrics is not None:
            return self._metrics
        a = self.arrays
        mp = self.config.metrics
        mask = self.cvr_mask()
        c = M.cvr(a["v"], self.config.cvr_v_desired)
        d_n, sigma_d = M.neighbour_distance_stats(a["p"])
        lam_mean, lam_min = M.lambda_stats(a["lam"])
        p_true_L = a["p"] - a["start"][:, None]
        nn = M.nearest_neighbour_distance(a["p"])
        out: dict[str, NDArray[Any]] = {
            "cvr_mean": M.cvr_mean(c, mask),
            "d_n": d_n,
            "sigma_d": sigma_d,
            "lambda_mean": lam_mean,
            "lambda_min": lam_min,
            "min_distance": M.min_pair_distance(a["p"]),
            "collisions": M.collision_count(a["p"], mp.collision_distance),
            "lost": (nn > mp.lost_distance).any(axis=1).sum(axis=1) * (nn.shape[-1] > 1),
            "v_error": M.velocity_error(a["v_est"], a["v"]),
            "p_error_final": M.final_position_error(a["p_est"], p_true_L),
            # from the start positions: the log begins after the first period, whose
            # stretch (up to v_max dt) had been missing
            "trajectory_length": M.trajectory_length(
                np.concatenate([a["start"][:, None], a["p"]], axis=1)
            ).mean(axis=1),
        }
        if "trk_P" in a and a["trk_P"].shape[0]:
            out["neighbour_nees"] = self.neighbour_nees()
        if self.config.goal.kind == "static":
            pc = a["p"][:, -1].mean(axis=1)
            out["goal_distance_final"] = np.hypot(*(pc - a["goal"]).T)
        else:
            pc = a["p"].mean(axis=2)
            dist = np.hypot(*(pc - a["target_p"]).transpose(2, 0, 1))
            half = dist.shape[1] // 2
            out["target_distance_mean"] = dist[:, half:].mean(axis=1)
            out["target_distance_final"] = dist[:, -1]
        self._metrics = out
        return out

    def track_errors(self) -> dict[str, NDArray[Any]]:
        """The error of every recorded neighbour track (needs ``log.tracks`` and a stack that
        exposes track covariances), one row per track and recorded instant.

        The errors are relative, as the controller uses them: ``(track position - own
        estimated position) - (true neighbour position - true own position)``, and the same
        for velocities (own estimated velocity), each against the track's own covariance
        block (a consistent filter gives 2, chi-square with 2 dof).

        Returns a dict of ``t``, ``world``, ``agent``, ``id`` ``(K,)``, ``p_error`` and
        ``v_error`` ``(K, 2)`` [m, m/s], ``p_nees`` and ``v_nees`` ``(K,)``; ``v_error`` and
        ``v_nees`` are NaN when the log lacks the own velocities (a log saved before they were
        recorded) or the covariances hold positions only.
        """
        return self._track_errors("track_errors")

    def _track_errors(self, what: str) -> dict[str, NDArray[Any]]:
        a = self.arrays
        if "trk_x" not in a:
            raise ValueError(
                f"{what}: the log has no tracks: run with log.tracks = true (--set log.tracks=true)"
            )
        x, rel = a["trk_x"], a["trk_true_rel"]
        K = x.shape[0]
        if "trk_P" not in a and K:  # with no record at all there is nothing to lack
            raise ValueError(
                f"{what}: the log has tracks but no track covariances: the stack "
                "has no track_covariance(world, agent, uav_id) to record them from"
            )
        P = a.get("trk_P", np.zeros((0, 6, 6)))
        e_p = (x[:, :2] - a["trk_p_est"]) - rel[:, :2]
        P_p = P[:, :2, :2] if P.shape[-1] > 2 else P
        if "trk_v_est" in a and P.shape[-1] >= 4:
            e_v = (x[:, 2:4] - a["trk_v_est"]) - rel[:, 2:4]
            n_v = M.nees(e_v, P[:, 2:4, 2:4])
        else:
            e_v, n_v = np.full((K, 2), np.nan), np.full(K, np.nan)
        return {
            "t": a["trk_t"],
            "world": a["trk_world"],
            "agent": a["trk_agent"],
            "id": a["trk_id"],
            "p_error": e_p,
            "v_error": e_v,
            "p_nees": M.nees(e_p, P_p),
            "v_nees": n_v,
        }

    def neighbour_nees(self) -> NDArray[np.float64]:
        """Mean position NEES of the neighbour tracks per world, ``(B,)``: the mean of
        :meth:`track_errors`' ``p_nees`` over each world's rows (2 for a consistent filter).
        NaN for a world with no track at the recorded instants (no error to average).
        """
        te = self._track_errors("neighbour_nees")
        B = self.config.n_worlds
        sums = np.bincount(te["world"], weights=te["p_nees"], minlength=B)
        cnt = np.bincount(te["world"], minlength=B)
        with np.errstate(invalid="ignore", divide="ignore"):
            return sums / cnt

    def cvr_series(self) -> NDArray[np.float64]:
        """CVR over time ``(B, T)`` (eq:cvr)."""
        return M.cvr(self.arrays["v"], self.config.cvr_v_desired)

    # ------------------------------------------------------------------ files
    def save(self, out_dir: str | Path, stem: str | None = None) -> list[Path]:
        """Write ``<stem>.npz``, ``<stem>.toml`` (the full configuration, with the seed) and,
        when pandas and pyarrow are installed, ``<stem>.parquet`` (one row per world, period
        and agent). Returns the paths written.

        ``stem`` (default ``<config.name>-seed<seed>``) is a file name in ``out_dir``: a str
        (or path) of at most 200 characters without a path separator or NUL, not ``.`` or
        ``..``; the seed must be an integer in [0, 2**63 - 1]. Either is refused with a
        ValueError naming it, before anything is written."""
        seed = check_seed("seed", self.seed)  # it is saved and names the files
        # A stem is a file name in out_dir, as config.name is ('../../x' had written outside)
        stem = (
            f"{self.config.name}-seed{seed}"
            if stem is None
            else check_file_stem("stem", os.fspath(stem) if isinstance(stem, os.PathLike) else stem)
        )
        from ..sweep import check_out_path

        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise ValueError(f"out_dir: {out} is a file, not a directory (the stem is `stem`)")
        # An empty out_dir, a parent that is a file, no permission: named, before writing.
        check_out_path("out_dir", out_dir, directory=True)
        paths = [out / f"{stem}.npz", out / f"{stem}.toml"]
        if "seed" in self.arrays:  # the archive's own entry (load() reads it as the seed)
            raise ValueError("arrays: 'seed' names the run's seed in the archive; rename it")
        payload: dict[str, Any] = {**self.arrays, "seed": np.int64(seed)}
        np.savez_compressed(paths[0], **payload)
        cfg = self.config.to_dict()
        cfg["seed"] = seed
        paths[1].write_text(
            f"# swarmfly run configuration (seed {seed}); rerun with: swarmfly run {stem}.toml\n"
            + _dumps(cfg)
        )
        pq = self.to_parquet(out / f"{stem}.parquet")
        if pq is not None:
            paths.append(pq)
        return paths

    def to_parquet(self, path: str | Path) -> Path | None:
        """Long-format table of the per-agent arrays as Parquet; None without pandas/pyarrow."""
        try:
            import pandas as pd
            import pyarrow  # noqa: F401
        except ImportError:
            return None
        a = self.arrays
        B, T, N = a["lam"].shape
        wi, ki, ni = np.meshgrid(np.arange(B), np.arange(T), np.arange(N), indexing="ij")
        cfg = self.config
        # The control period of each logged row (1-based, t = period * dt): periods 1,
        # 1 + every, ... and the last (LogParams.every); the row index had been written.
        period = np.minimum(np.arange(T) * cfg.log.every, cfg.n_steps - 1) + 1
        cols: dict[str, Any] = {
            "world": wi.ravel(),
            "period": period[ki.ravel()],
            "t": a["t"][ki.ravel()],
            "agent": ni.ravel(),
        }
        for name, d in _LOG_AGENT.items():
            if d:
                cols[f"{name}_x"] = a[name][..., 0].ravel()
                cols[f"{name}_y"] = a[name][..., 1].ravel()
            else:
                cols[name] = a[name].ravel()
        pd.DataFrame(cols).to_parquet(path)
        return Path(path)

    @classmethod
    def load(cls, npz_path: str | Path) -> SimLog:
        """Read a log written by :meth:`save` (the ``.toml`` beside it gives the config).

        Raises ValueError naming the file when it is not such a log: not an ``.npz``
        archive (or corrupt), without its seed or one of its arrays, or with arrays whose
        shapes are not those of its configuration (worlds, agents, logged periods); the
        configuration's own errors name its key (KeyError for an unknown one)."""
        import zipfile

        p = Path(npz_path)
        what = f"npz_path: {p}"
        if p.suffix != ".npz":  # the .toml or .parquet beside it: name the file to give
            raise ValueError(f"{what}: give the log's .npz file ({p.with_suffix('.npz').name})")
        single = False
        try:
            # Our own handle: np.load left the file open when the archive was corrupt.
            with open(p, "rb") as fh:
                f = np.load(fh, allow_pickle=False)
                single = not isinstance(f, np.lib.npyio.NpzFile)
                if not single:
                    with f:
                        arrays = {k: f[k] for k in f.files if k != "seed"}
                        seed_arr = f["seed"] if "seed" in f.files else None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{what} cannot be read as a saved log ({exc})") from None
        if single:
            raise ValueError(f"{what} is a single array, not a log saved by SimLog.save (.npz)")
        if seed_arr is None or seed_arr.shape != () or seed_arr.dtype.kind not in "iu":
            raise ValueError(f"{what} has no integer 'seed': not a log saved by SimLog.save")
        seed = check_seed(f"{what} seed", seed_arr.item())
        cfg = load_config(p.with_suffix(".toml"))
        _check_arrays(what, arrays, cfg)
        # The run flew its configuration's periods; its wall time is not saved (a re-run's
        # .npz is bit for bit the same file), so the loaded real_time_factor is NaN.
        return cls(config=cfg, seed=seed, arrays=arrays, n_steps=cfg.n_steps)


def _check_arrays(what: str, arrays: dict[str, NDArray[Any]], cfg: SimConfig) -> None:
    """The arrays :meth:`SimLog.save` writes, with the shapes of their configuration."""
    B, N = cfg.n_worlds, cfg.n_agents
    missing = sorted({"t", "start", "goal", "target_p", "n_obs", *_LOG_AGENT} - set(arrays))
    if missing:
        raise ValueError(f"{what} lacks the arrays {missing}: not a log saved by SimLog.save")
    T = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
    want = {
        "t": (T,),
        "n_obs": (T,),
        "start": (B, N, 2),
        "goal": (B, 2),
        "target_p": (B, T, 2),
        **{k: (B, T, N, 2) if d else (B, T, N) for k, d in _LOG_AGENT.items()},
    }
    for k, shape in want.items():
        if arrays[k].shape != shape:
            raise ValueError(
                f"{what}: array {k!r} has shape {arrays[k].shape}, its configuration "
                f"({B} worlds x {N} agents, {T} logged periods) gives {shape}"
            )


def _pack_tracks(rows: list[tuple[Any, ...]]) -> dict[str, NDArray[Any]]:
    K = len(rows)
    out: dict[str, NDArray[Any]] = {
        "trk_t": np.array([r[0] for r in rows], dtype=float),
        "trk_world": np.array([r[1] for r in rows], dtype=np.int32),
        "trk_agent": np.array([r[2] for r in rows], dtype=np.int32),
        "trk_id": np.array([r[3] for r in rows], dtype=np.int32),
        "trk_x": np.array([r[4] for r in rows], dtype=float).reshape(K, 6),
        "trk_true_rel": np.array([r[6] for r in rows], dtype=float).reshape(K, 4),
        "trk_p_est": np.array([r[7] for r in rows], dtype=float).reshape(K, 2),
        "trk_v_est": np.array([r[8] for r in rows], dtype=float).reshape(K, 2),
    }
    if K and rows[0][5] is not None:
        out["trk_P"] = np.array([r[5] for r in rows], dtype=float)
    return out


def _dumps(d: dict[str, Any]) -> str:
    from .config import dumps_toml

    return dumps_toml(d)


def run(
    config: SimConfig | str | Path,
    seed: int | None = None,
    *,
    stack: StackLike | None = None,
    progress: bool = False,
    overrides: dict[str, Any] | None = None,
) -> SimLog:
    """Run one scenario (preset name, TOML path or :class:`SimConfig`) and return its log.

    Examples
    --------
    >>> import swarmfly.sim as sim
    >>> log = sim.run("paper-static-goal", seed=0, overrides={"comm.enabled": True})  # doctest: +SKIP
    >>> log.metrics()["cvr_mean"]                                   # doctest: +SKIP
    """
    if not isinstance(config, SimConfig) or overrides:
        if isinstance(config, SimConfig):
            from .config import apply_overrides

            config = SimConfig.from_dict(apply_overrides(config.to_dict(), overrides))
        else:
            check_source("config", config)
            config = load_config(config, overrides)
    return Simulation(config, seed=seed, stack=stack).run(progress=progress)
