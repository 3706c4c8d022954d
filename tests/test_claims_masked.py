"""The claims about "the masked methods" compare the learned masks with DQN, nothing else."""

from __future__ import annotations

from safecli.report import claims


def test_learning_claim_compares_only_learned_mask_methods(monkeypatch):
    seeds = {s: 0.1 * (s + 1) for s in range(3)}
    algos = ["dqn", "two-dqn", "joint-dqn", "vi-dqn", "penalty-dqn", "lagrangian-dqn"]
    rates = {("subhunt", a): dict(seeds) for a in algos}
    monkeypatch.setattr(claims, "learning_unsafe_rates", lambda engine, preset: rates)
    rows = claims._learning_claims(None, "paper")
    assert [r["comparison"] for r in rows] == ["joint-dqn < dqn", "two-dqn < dqn"]
