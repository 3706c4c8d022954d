"""Masked exploration (the paper's Algorithm 1, eq. 4–5).

``A_safe(s) = {a : P_safe(s, a) ≥ θ}``, and when that set is empty, ``{argmax_a P_safe}``.
These functions work on numpy arrays or torch tensors of shape ``[..., A]``.

They are the whole mask vocabulary. Where P_safe comes from is each trainer's
``p_safe(obs, state, models)`` (a learned network reads ``obs``, VI-DQN's ground truth
reads the simulator ``state``) and, for kept policies, `Policy.p_safe(obs, state)`; the
rule that turns it into allowed actions is `agents.mask_rules.allowed_by_rule` (which
calls these for the paper's absolute θ). There is no mask class: see docs/ARCHITECTURE.md.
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
