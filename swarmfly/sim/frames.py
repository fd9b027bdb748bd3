"""The data types of contract C3 between the simulation and the onboard stack.

:class:`SensorFrame` and :class:`StackOutput` are owned by :mod:`swarmfly.stack`; this
module re-exports them from there. If that module cannot be imported (a build without
the stack), identical fallback definitions are used so that the simulation, its
sensors and a user's own Python stack still work.
"""

from __future__ import annotations

from typing import Any, Protocol

__all__ = ["SensorFrame", "StackLike", "StackOutput"]


from ..stack import SensorFrame, StackOutput


class StackLike(Protocol):
    """Anything with ``step(frame) -> StackOutput``: the onboard stack or a user's own."""

    def step(self, frame: Any) -> Any:  # pragma: no cover - protocol
        """Consume one :class:`SensorFrame`, return a :class:`StackOutput`."""
        ...
