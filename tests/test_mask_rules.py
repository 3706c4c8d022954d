"""The mask rules: the paper's per-step threshold, the relative one and the risk budget —
and the budget's guarantee on an exact P_safe, which the paper's rule does not have."""

from __future__ import annotations

import numpy as np
import pytest

from safecli.agents.mask_rules import RiskBudget, allowed_by_rule


def test_budget_allows_gaps_up_to_what_is_left_and_spends_the_taken_gap():
    p = np.array([[0.99, 1.0, 0.95], [0.5, 0.2, 0.49]])
    b = RiskBudget(theta=0.98, rows=2)  # 0.02 of risk to spend per episode
    allowed, exhausted = b.allowed(p)
    assert allowed.tolist() == [[True, True, False], [True, False, True]]
    assert not exhausted.any()
    b.spend(p, np.array([0, 0]))  # row 0 spends 0.01, row 1 spends nothing (the argmax)
    assert b.left == pytest.approx([0.01, 0.02])
    b.spend(p, np.array([0, 2]))
    assert b.left == pytest.approx([0.0, 0.01])
    allowed, exhausted = b.allowed(p)
    assert allowed.tolist() == [[False, True, False], [True, False, True]]
    assert exhausted.tolist() == [True, False]
    b.keep(np.array([1]))  # row 0's episode ended
    assert b.left == pytest.approx([0.01])


def test_budget_never_empties_the_set_and_ties_cost_nothing():
    rng = np.random.default_rng(0)
    p = rng.uniform(size=(200, 5)).astype(np.float32)
    p[:, 3] = p.max(-1)  # a tie with the maximum
    b = RiskBudget(theta=1.0, rows=200)
    allowed, _ = b.allowed(p)
    assert allowed.any(-1).all() and allowed[:, 3].all()
    b.spend(p, np.full(200, 3))
    assert (b.left == 0).all()


def _chain_success(rule: str, theta: float, steps: int, risk: float) -> float:
    """A chain of ``steps`` decisions to the goal: "wait" (P_safe 1: never fails) or "go"
    (fails with probability ``risk``, P_safe 1 − risk). The reward learner always prefers
    "go". Exact P(goal) of the deployed policy under ``rule``."""
    p = np.array([[1.0, 1.0 - risk]])  # [wait, go]; both lead on to the next decision
    budget = RiskBudget(theta, 1) if rule == "budget" else None
    success = 1.0
    for _ in range(steps):
        allowed = budget.allowed(p)[0] if budget else allowed_by_rule(p, theta, rule)[0]
        action = 1 if allowed[0, 1] else 0
        if budget:
            budget.spend(p, np.array([action]))
        success *= 1.0 - risk if action == 1 else 1.0
    return success


@pytest.mark.parametrize("theta", [0.9, 0.99, 0.999])
def test_budget_bounds_the_episodes_risk_where_the_per_step_rule_does_not(theta):
    # V(s0) = 1 (waiting is always safe), so the budget's bound is P(goal) ≥ θ.
    risk = 1 - theta
    assert _chain_success("budget", theta, 30, risk) >= theta - 1e-12
    per_step = _chain_success("absolute", theta, 30, risk)
    assert per_step == pytest.approx(theta**30)  # every step adds 1 − θ of new risk
    assert per_step < theta
