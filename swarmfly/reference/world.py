"""NumPy reference of the simulation's kinematic dynamics (C++: ``cpp/src/dynamics.cpp``).

The loop :meth:`swarmfly.sim.World.step` ran before the kernel moved to C++; the tests
compare the two to 1e-12.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["clip_norm", "step_dynamics", "wrap_angle"]


def wrap_angle(a: Any) -> Any:
    """Wrap to ``[-pi, pi)``."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def clip_norm(x: NDArray[np.float64], limit: float) -> NDArray[np.float64]:
    """Scale the rows of ``x (..., 2)`` longer than ``limit`` to length ``limit``."""
    n2 = x[..., 0] ** 2 + x[..., 1] ** 2
    if n2.max(initial=0.0) <= limit * limit:
        return x
    scale = np.minimum(1.0, limit / np.maximum(np.sqrt(n2), 1e-300))
    return x * scale[..., None]


def step_dynamics(
    dyn: Any,
    dt: float,
    v_cmd: NDArray[np.float64],
    heading_cmd: NDArray[np.float64],
    tau: NDArray[np.float64],
    gust_noise: NDArray[np.float64] | None,
    p: NDArray[np.float64],
    v: NDArray[np.float64],
    u: NDArray[np.float64],
    gust: NDArray[np.float64],
    heading: NDArray[np.float64],
) -> tuple[NDArray[np.float64], ...]:
    """One period of ``(..., 2)`` UAV states; returns new ``p, v, u, gust, heading, acc_mean``.

    ``dyn`` is a :class:`swarmfly.sim.DynamicsParams`; ``tau`` has the shape of ``heading``;
    ``gust_noise`` is ``(substeps, *heading.shape, 2)`` unit normals (None without gusts).
    """
    vc = clip_norm(v_cmd, dyn.v_max)
    h = dt / dyn.substeps
    ed = np.exp(-h / tau)[..., None]
    v0 = v
    psi = heading
    hc_keep = np.where(np.isnan(heading_cmd), psi, heading_cmd)
    gusty = dyn.gust_sigma > 0
    phi = math.exp(-h / dyn.gust_tau)
    q = dyn.gust_sigma * math.sqrt(1.0 - phi * phi)
    g = gust
    for k in range(dyn.substeps):
        un = vc + (u - vc) * ed
        du = clip_norm(un - u, dyn.a_max * h)
        u = clip_norm(u + du, dyn.v_max)
        if gusty:
            assert gust_noise is not None
            g = phi * g + q * gust_noise[k]
            vn = u + g
        else:
            vn = u
        p = p + 0.5 * (v + vn) * h
        v = vn
        dpsi = np.clip(
            wrap_angle(hc_keep - psi), -dyn.heading_rate_max * h, dyn.heading_rate_max * h
        )
        psi = wrap_angle(psi + dpsi)
    return p, v, u, g, psi, (v - v0) / dt
