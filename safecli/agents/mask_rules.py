"""Which actions a P_safe estimate allows: the paper's rule and one that bounds the risk
given up relative to the safest action.

- ``"absolute"`` (the paper, eq. 4–5): ``{a : P(s, a) ≥ θ}``, else ``{argmax P}``. Each
  decision may add up to 1 − θ of new risk, so over an episode risk accumulates.
- ``"relative"``: ``{a : P(s, a) ≥ θ · max_a' P(s, a')}``. With an exact P_safe, a policy
  that keeps to it for an episode of at most k decisions reaches the goal with
  probability ≥ θᵏ · max_a P(s₀, a) (each step keeps a θ share of the best achievable;
  induction on k), and in a state where every action is risky it keeps the near-safest
  ones rather than one argmax. The set is never empty, so it has no fallback.
"""

from __future__ import annotations

import numpy as np

from safecli.agents.masking import allowed_actions, fallback_fired


def allowed_by_rule(p_safe: np.ndarray, theta: float, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """(allowed bool[..., A], fallback bool[...]) of ``p_safe[..., A]`` under ``rule``."""
    if rule == "absolute":
        return allowed_actions(p_safe, theta), fallback_fired(p_safe, theta)
    if rule == "relative":
        p_safe = np.asarray(p_safe)
        allowed = p_safe >= theta * p_safe.max(-1, keepdims=True)
        return allowed, np.zeros(allowed.shape[:-1], dtype=bool)
    raise ValueError(f"unknown mask rule {rule!r}")
