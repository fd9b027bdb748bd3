"""Vectorized kinematic swarm simulation: B worlds x N UAVs, sensors, closed-loop runner.

>>> import swarmfly.sim as sim
>>> cfg = sim.load_config("paper-static-goal", {"comm.enabled": True})
>>> cfg.comm.enabled, cfg.n_agents, cfg.duration
(True, 6, 55.0)
>>> log = sim.Simulation(cfg, seed=0).run(progress=True)       # doctest: +SKIP
>>> log.metrics()["d_n"], log.save("results/")                 # doctest: +SKIP

Modules: :mod:`~swarmfly.sim.world` (truth and kinematics), :mod:`~swarmfly.sim.sensors`
(UVDAR, IMU, VIO, comm, target), :mod:`~swarmfly.sim.config` (TOML scenarios, presets),
:mod:`~swarmfly.sim.runner` (closed loop, logs), :mod:`~swarmfly.sim.frames` (contract C3 types).
"""

from __future__ import annotations

from .config import (
    LogParams,
    MetricsParams,
    SimConfig,
    apply_overrides,
    list_presets,
    load_config,
    preset_path,
)
from .frames import SensorFrame, StackOutput
from .runner import SimLog, Simulation, make_stack, run
from .sensors import (
    GROUND_PRESETS,
    Comm,
    CommParams,
    Imu,
    ImuParams,
    TargetSensor,
    TargetSensorParams,
    Uvdar,
    UvdarParams,
    Vio,
    VioParams,
)
from .world import DynamicsParams, FormationParams, GoalParams, TargetParams, World

__all__ = [
    "GROUND_PRESETS",
    "Comm",
    "CommParams",
    "DynamicsParams",
    "FormationParams",
    "GoalParams",
    "Imu",
    "ImuParams",
    "LogParams",
    "MetricsParams",
    "SensorFrame",
    "SimConfig",
    "SimLog",
    "Simulation",
    "StackOutput",
    "TargetParams",
    "TargetSensor",
    "TargetSensorParams",
    "Uvdar",
    "UvdarParams",
    "Vio",
    "VioParams",
    "World",
    "apply_overrides",
    "list_presets",
    "load_config",
    "make_stack",
    "preset_path",
    "run",
]
