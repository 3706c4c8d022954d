"""Linear schedules (ε, β, γ_safe) as functions of the step within a budget."""

from __future__ import annotations


def linear(start: float, end: float, fraction: float, step: int, budget: int) -> float:
    """``start`` → ``end`` linearly over ``fraction·budget`` steps, then held at ``end``."""
    horizon = max(1.0, fraction * budget)
    progress = min(1.0, step / horizon)
    return start + (end - start) * progress
