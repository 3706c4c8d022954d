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


def test_confirmation_seeds_are_their_own_subset(monkeypatch):
    """Seeds ≥ 1000 get their own verdicts beside all seeds, labelled in the JSON."""
    import pandas as pd

    design = {s: 1.0 + 0.1 * s for s in range(5)}
    fresh = {1000 + s: 5.0 + 0.1 * s for s in range(5)}
    low = {s: v - 0.5 for s, v in {**design, **fresh}.items()}

    def row(algo, unsafe):
        return {
            "preset": "paper",
            "env": "continuum",
            "algo": algo,
            "return_mean": 1.0,
            "seed_unsafe_pct": unsafe,
            "seed_returns": dict.fromkeys(unsafe, 1.0),
        }

    table = pd.DataFrame([row("dqn", {**design, **fresh}), row("two-dqn", low),
                          row("joint-dqn", low)])  # fmt: skip
    monkeypatch.setattr(claims, "learning_unsafe_rates", lambda engine, preset: {})
    monkeypatch.setattr(claims, "_sweep_claims", lambda engine, preset, keep: [])
    monkeypatch.setattr(claims, "_mask_claims", lambda engine, keep: [])
    _, df = claims.claims_frame(None, table)
    assert list(dict.fromkeys(df["seeds"])) == ["all", "confirmation"]
    first = df[(df["claim"] == 1) & (df["comparison"] == "two-dqn < dqn")].set_index("seeds")
    assert first.loc["all", "n"] == 10 and first.loc["confirmation", "n"] == 5
    text = claims.to_markdown("paper", df)
    assert "Confirmation seeds (≥ 1000) alone" in text
    assert "| confirmation | Continuum World |" in text
    s = claims.summary(df)
    assert set(s["seeds"]) == {"all", "confirmation"}
