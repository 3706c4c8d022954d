"""Masked exploration (the paper's Algorithm 1, eq. 4–5).

``A_safe(s) = {a : P_safe(s, a) ≥ θ}``, and when that set is empty, ``{argmax_a P_safe}``.
These functions work on numpy arrays or torch tensors of shape ``[..., A]``.
"""

from __future__ import annotations

import numpy as np


def allowed_actions(p_safe: np.ndarray, theta: float) -> np.ndarray:
    """bool[..., A]: the safe action set, with the argmax fallback where it is empty."""
    p_safe = np.asarray(p_safe)
    allowed = p_safe >= theta
    empty = ~allowed.any(-1)
    if empty.any():
        best = p_safe.argmax(-1)
        fallback = np.zeros_like(allowed)
        np.put_along_axis(fallback, best[..., None], True, axis=-1)
        allowed = np.where(empty[..., None], fallback, allowed)
    return allowed


def fallback_fired(p_safe: np.ndarray, theta: float) -> np.ndarray:
    """bool[...]: no action reaches θ, so the mask fell back to argmax P_safe."""
    return ~(np.asarray(p_safe) >= theta).any(-1)


class SafetyMask:
    """``SafetyMask(source, θ)``: the safe action set of the states a simulator holds.

    ``source`` is anything with ``p_safe(state) -> float[n, A]`` taking a simulator's state
    dict: a ground-truth solution (VI-DQN) or a wrapper around a learned network.
    """

    def __init__(self, source, theta: float):
        if not 0.0 <= theta <= 1.0:
            raise ValueError(f"theta must be in [0, 1], got {theta}")
        self.source = source
        self.theta = float(theta)

    def p_safe(self, state: dict[str, np.ndarray]) -> np.ndarray:
        return np.asarray(self.source.p_safe(state))

    def allowed(self, state: dict[str, np.ndarray], theta: float | None = None) -> np.ndarray:
        return allowed_actions(self.p_safe(state), self.theta if theta is None else theta)
