"""Perfect sensing: the controller flies on the true relative states (no sensors, no filters).

This is the model csviragh/robotsim simulates for the Vásárhelyi baseline and the
reference the onboard stack is compared with: every UAV knows exactly the position and
velocity of every UAV within ``uvdar.max_range`` (no field-of-view limit, no noise), its
own velocity, and the goal or target. ``mode = "perfect"`` in a scenario selects it;
``controller = "flocking"`` runs the paper's law (eq:control with eq:position_error,
eq:weight, eq:vg), ``"vasarhelyi"`` the reactive baseline, both from the C++ core in one
batched call per period for all B x N agents (:class:`swarmfly.FlockingController`,
:class:`swarmfly.VasarhelyiController`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import dataclass_from_dict
from ._common import pair_search
from .config import SimConfig
from .frames import StackOutput
from .world import World

__all__ = ["PerfectSensing"]


def _controller(kind: str, table: dict[str, Any]) -> Any:
    """The controller with parameters from the ``[control]`` table (unknown keys raise
    KeyError, bad values ValueError, both naming ``control.<key>``)."""
    from .. import control

    if kind == "flocking":
        return control.FlockingController(
            dataclass_from_dict(control.FlockingParams, table, "control")
        )
    return control.VasarhelyiController(
        dataclass_from_dict(control.VasarhelyiParams, table, "control")
    )


class PerfectSensing:
    """A stack stand-in that reads the world truth (perfect sensing), for baselines.

    Parameters
    ----------
    world : World
        The truth it reads (this is the one place besides the metrics that may).
    config : SimConfig
        ``controller``, ``[control]`` (controller parameters), ``uvdar.max_range`` (the
        sensing radius) and ``dt`` are used. The flocking law's command is limited in
        acceleration (``control.a_max``) as the onboard stack limits its own; the estimates
        are exact (zero covariances).
    """

    needs_frame = False  #: the runner skips sensor simulation for it

    def __init__(self, world: World, config: SimConfig) -> None:
        if not isinstance(world, World):
            raise ValueError(f"world: must be a swarmfly.sim.World, got {type(world).__name__}")
        if not isinstance(config, SimConfig):
            raise ValueError(f"config: must be a SimConfig, got {type(config).__name__}")
        self.world = world
        self.kind = config.controller
        self.controller = _controller(self.kind, config.control)
        self.radius = config.uvdar.max_range
        B, N = world.n_worlds, world.n_agents
        self._lam = np.ones((B, N))
        self._is_target = np.full(B * N, world.is_target, dtype=bool)
        self.dt = config.dt
        #: the last command of each agent, for the flocking law's acceleration limit (as the
        #: onboard stack applies it); None before the first period
        self._v_prev: NDArray[np.float64] | None = None

    def step(self, frame: Any = None) -> Any:
        """One batched controller call on the true relative states; returns a StackOutput."""
        w_ = self.world
        B, N = w_.n_worlds, w_.n_agents
        w, i, j = pair_search(w_.p, self.radius)
        a, b = w * N + i, w * N + j
        p = w_.p.reshape(-1, 2)
        v = w_.v.reshape(-1, 2)
        rel_p = p[b] - p[a]
        rel_v = v[b] - v[a]
        m = a.shape[0]
        # Exact estimates: zero covariances (the controller takes them as PSD). It had been
        # 1e-4 (a 0.01 m sigma), and control.max_position_sigma < 0.01 m had dropped every
        # neighbour.
        cov = np.zeros((m, 2, 2))
        goal = w_.target_p if w_.is_target else w_.goal
        goal_rel = (goal[:, None, :] - w_.p).reshape(-1, 2)
        ids = b - w * N
        kw: dict[str, Any] = {
            "goal_rel": goal_rel,
            "goal_is_target": self._is_target,
            "obs_id": ids,
        }
        if self.kind == "vasarhelyi":
            kw["own_velocity"] = v
        out = self.controller.command(a, rel_p, rel_v, cov, **kw)
        v_d = np.asarray(out.v_d)
        if self.kind == "flocking":
            # The law's acceleration limit, as the onboard stack applies it (control.a_max had
            # been ignored here); the first period starts from the true velocity held to
            # v_max, as the stack's starts from its own estimate.
            if self._v_prev is None:
                v_max = self.controller.params.v_max
                speed = np.hypot(v[:, 0], v[:, 1])
                scale = np.minimum(1.0, v_max / np.maximum(speed, 1e-300))
                self._v_prev = v * scale[:, None]
            v_d = self.controller.limit_acceleration(self._v_prev, v_d, self.dt)
            self._v_prev = v_d
        v_cmd: NDArray[np.float64] = v_d.reshape(B, N, 2)
        heading = np.asarray(out.heading).reshape(B, N)
        return StackOutput(
            v_cmd=v_cmd,
            heading_cmd=heading,
            p_est=w_.p - w_.start,
            v_est=w_.v.copy(),
            lam=self._lam,
            n_neighbours=np.asarray(out.n_selected, dtype=np.int32).reshape(B, N),
        )
