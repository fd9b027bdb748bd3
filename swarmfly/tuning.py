"""(placeholder: filled by the issue that implements this subsystem)"""

from __future__ import annotations

__all__: list[str] = []
