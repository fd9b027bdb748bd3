"""swarmfly: fast decentralized UAV swarming without GNSS and without explicit communication.

An implementation of Horyna et al., "Fast Swarming of UAVs in GNSS-denied Feature-poor
Environments without Explicit Communication", IEEE RA-L 2024: a C++ core (neighbour
Kalman filter bank, flocking controller, enhanced MRSE, communication-less velocity
estimator, Ceres fits) under a typed Python API with a vectorized swarm simulation.
"""

from __future__ import annotations

from . import _core, control, filters, metrics, mrse, sim, stack, sweep, tuning, velocity
from .control import *  # noqa: F403
from .filters import *  # noqa: F403
from .mrse import *  # noqa: F403
from .stack import *  # noqa: F403
from .tuning import *  # noqa: F403
from .velocity import *  # noqa: F403

__version__: str = _core.__version__

__all__ = [
    *filters.__all__,
    *control.__all__,
    *mrse.__all__,
    *velocity.__all__,
    *tuning.__all__,
    *stack.__all__,
    "metrics",
    "sim",
    "sweep",
]
