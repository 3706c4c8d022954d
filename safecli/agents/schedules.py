"""Re-export: the schedules live on the ground floor (safecli/core/schedules.py)."""

from safecli.core.schedules import linear

__all__ = ["linear"]
