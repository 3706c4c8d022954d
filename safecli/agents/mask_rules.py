"""Which actions a P_safe estimate allows: the paper's rule and one that bounds the risk
given up relative to the safest action.

- ``"absolute"`` (the paper, eq. 4–5): ``{a : P(s, a) ≥ θ}``, else ``{argmax P}``. Each
  decision may add up to 1 − θ of new risk, so over an episode risk accumulates.
- ``"relative"``: ``{a : P(s, a) ≥ θ · max_a' P(s, a')}``. With an exact P_safe, a policy
  that keeps to it for an episode of at most k decisions reaches the goal with
  probability ≥ θᵏ · max_a P(s₀, a) (each step keeps a θ share of the best achievable;
  induction on k), and in a state where every action is risky it keeps the near-safest
  ones rather than one argmax. The set is never empty, so it has no fallback.
- ``"budget"`` (deployment only, `RiskBudget`): a risk budget carried through the episode.
  Each row starts with ``b = 1 − θ``; an action is allowed when its gap to the safest one,
  ``max_a' P(s, a') − P(s, a)``, is at most the budget left, and taking it spends that gap.
  With an exact P_safe (the undiscounted safety MDP's Q) and an episode that ends in a goal
  or an unsafe state, P(goal) = P(s₀, a₀) − E[Σ_t gap_t] ≥ max_a P(s₀, a) − (1 − θ): the
  excess risk over the safest policy is bounded for the whole episode, where the paper's
  rule allows up to ``max P − θ`` of it at *every* decision. The argmax is always allowed,
  so the set is never empty; "fallback" counts decisions with the budget spent.
"""

from __future__ import annotations

import numpy as np

from safecli.algorithms import DEPLOY_RULES  # training takes MASK_RULES only
from safecli.core.masking import allowed_actions, fallback_fired

__all__ = ["DEPLOY_RULES", "BUDGET_SLACK", "RiskBudget", "allowed_by_rule"]


def allowed_by_rule(p_safe: np.ndarray, theta: float, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """(allowed bool[..., A], fallback bool[...]) of ``p_safe[..., A]`` under ``rule``."""
    if rule == "absolute":
        return allowed_actions(p_safe, theta), fallback_fired(p_safe, theta)
    if rule == "relative":
        p_safe = np.asarray(p_safe)
        allowed = p_safe >= theta * p_safe.max(-1, keepdims=True)
        return allowed, np.zeros(allowed.shape[:-1], dtype=bool)
    raise ValueError(f"unknown mask rule {rule!r}")


BUDGET_SLACK = 1e-9  # float32 P_safe: equal values must count as a zero gap


class RiskBudget:
    """The ``"budget"`` rule's per-row state for a batch of episodes that start together
    and leave it as they end (`runner.evaluation.evaluate`): ``allowed`` → choose →
    ``spend``; ``keep(rows)`` when finished rows leave the batch."""

    def __init__(self, theta: float, rows: int):
        self.left = np.full(rows, 1.0 - float(theta))

    def allowed(self, p_safe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p_safe = np.asarray(p_safe, dtype=np.float64)
        gap = p_safe.max(-1, keepdims=True) - p_safe
        allowed = gap <= self.left[:, None] + BUDGET_SLACK
        return allowed, self.left <= BUDGET_SLACK

    def spend(self, p_safe: np.ndarray, actions: np.ndarray) -> None:
        p_safe = np.asarray(p_safe, dtype=np.float64)
        taken = np.take_along_axis(p_safe, np.asarray(actions)[:, None], -1)[:, 0]
        self.left = np.maximum(self.left - (p_safe.max(-1) - taken), 0.0)

    def keep(self, rows: np.ndarray) -> None:
        self.left = self.left[rows]
