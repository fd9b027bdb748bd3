"""Vectorized kinematic swarm simulation (placeholder: filled by the simulation issue)."""

from __future__ import annotations

__all__: list[str] = []
