"""The data types of contract C3 between the simulation and the onboard stack.

:class:`SensorFrame` and :class:`StackOutput` are owned by :mod:`swarmfly.stack`; this
module re-exports them from there. If that module cannot be imported (a build without
the stack), identical fallback definitions are used so that the simulation, its
sensors and a user's own Python stack still work.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["HAVE_STACK", "SensorFrame", "StackLike", "StackOutput"]


@dataclass
class _SensorFrame:
    """Everything the UAVs sensed during one control period ending at time ``t`` (C3)."""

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


@dataclass
class _StackOutput:
    """Commands and estimates of all agents after one period (C3)."""

    v_cmd: NDArray[np.float64]
    heading_cmd: NDArray[np.float64]
    p_est: NDArray[np.float64]
    v_est: NDArray[np.float64]
    lam: NDArray[np.float64]
    n_neighbours: NDArray[np.int32]


try:  # the real types, when the stack is built
    from ..stack import SensorFrame, StackOutput  # type: ignore[attr-defined]

    HAVE_STACK = True
except ImportError:  # pragma: no cover - depends on the build
    SensorFrame = _SensorFrame  # type: ignore[misc,assignment]
    StackOutput = _StackOutput  # type: ignore[misc,assignment]
    HAVE_STACK = False


class StackLike(Protocol):
    """Anything with ``step(frame) -> StackOutput``: the onboard stack or a user's own."""

    def step(self, frame: Any) -> Any:  # pragma: no cover - protocol
        """Consume one :class:`SensorFrame`, return a :class:`StackOutput`."""
        ...
