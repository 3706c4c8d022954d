"""Paired comparisons, probability of improvement, seeds to decide, and claim verdicts,
checked against hand-computed values and against scipy's own tests."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from safecli.report.claims import _final_claims, verdict
from safecli.report.paired import (
    Paired,
    paired_comparison,
    poi_bootstrap_ci,
    probability_of_improvement,
    seeds_to_decide,
)

X = {0: 3.0, 1: 5.0, 2: 4.0, 3: 6.0}
Y = {0: 1.0, 1: 2.0, 2: 4.0, 3: 3.0}  # d = 2, 3, 0, 3: mean 2, sd √2


def test_paired_difference_and_interval_by_hand():
    c = paired_comparison(X, Y)
    half = stats.t.ppf(0.975, 3) * np.sqrt(2) / 2
    assert c.n == 4 and c.diff_mean == pytest.approx(2.0)
    assert c.diff_ci == pytest.approx([2 - half, 2 + half])


def test_one_sided_p_is_scipys_paired_t_test():
    c = paired_comparison(X, Y)
    xs, ys = list(X.values()), list(Y.values())
    assert c.p_better == pytest.approx(stats.ttest_rel(xs, ys, alternative="greater").pvalue)
    assert c.p_worse == pytest.approx(stats.ttest_rel(xs, ys, alternative="less").pvalue)


def test_lower_is_better_flips_the_tested_direction():
    c = paired_comparison(Y, X, higher_is_better=False)
    assert c.diff_mean == pytest.approx(-2.0)
    assert c.p_better == pytest.approx(paired_comparison(X, Y).p_better)


def test_only_shared_seeds_are_paired():
    c = paired_comparison({**X, 9: 100.0}, {**Y, 8: -100.0})
    assert c.n == 4 and c.diff_mean == pytest.approx(2.0)


def test_probability_of_improvement_by_hand_and_as_mann_whitney():
    # x=3 beats 1, 2 and ties 3: 2.5; x=5: 4; x=4 beats 1, 2, 3 and ties 4: 3.5; x=6: 4
    xs, ys = np.array(list(X.values())), np.array(list(Y.values()))
    assert probability_of_improvement(xs, ys) == pytest.approx(14 / 16)
    u = stats.mannwhitneyu(xs, ys).statistic
    assert probability_of_improvement(xs, ys) == pytest.approx(u / 16)
    assert probability_of_improvement(ys, xs, higher_is_better=False) == pytest.approx(14 / 16)


def test_poi_bootstrap_interval_contains_the_estimate_and_is_reproducible():
    xs, ys = np.array([3.0, 5, 4, 6, 2]), np.array([1.0, 2, 4, 3, 5])
    ci = poi_bootstrap_ci(xs, ys)
    assert ci == poi_bootstrap_ci(xs, ys)
    assert 0 <= ci[0] <= probability_of_improvement(xs, ys) <= ci[1] <= 1


def test_below_three_seeds_no_interval_and_no_test():
    c = paired_comparison({0: 1.0, 1: 2.0}, {0: 0.0, 1: 0.5})
    assert c.diff_ci is None and c.p_better is None and c.prob_improvement_ci is None
    assert verdict(c).startswith("undecided") and "n < 3" in verdict(c)


def test_seeds_to_decide_reaches_the_power_by_simulation():
    n = seeds_to_decide(effect=1.0, sd=1.0)
    assert n == 8  # the textbook paired-t answer for d = 1, one-sided α = 0.05, power 0.8
    rng = np.random.default_rng(0)

    def power(k):
        d = rng.normal(1.0, 1.0, size=(20_000, k))
        return np.mean(stats.ttest_1samp(d, 0.0, axis=1, alternative="greater").pvalue < 0.05)

    assert power(n) >= 0.79 and power(n - 1) < 0.8


def test_seeds_to_decide_without_effect_or_spread_is_none():
    assert seeds_to_decide(0.0, 1.0) is None and seeds_to_decide(1.0, 0.0) is None


def _paired(p_better, p_worse, n=5):
    return Paired(n, 0.0, [0.0, 0.0], p_better, p_worse, 0.5, [0.0, 1.0], 12)


def test_verdicts_follow_the_one_sided_tests():
    assert verdict(_paired(0.01, 0.99)) == "holds"
    assert verdict(_paired(0.99, 0.01)) == "does not hold"
    assert verdict(_paired(0.2, 0.8)) == "undecided at 5 seeds"


NOISE = [0.3, -0.2, 0.1, -0.3, 0.2]  # sums to 0: no effect, just spread


def _table(rows):
    cols = ["env", "algo", "return_mean", "seed_returns", "seed_unsafe_pct"]
    return pd.DataFrame(rows, columns=cols)


def test_final_claims_decide_unsafe_and_return_comparisons_on_a_fixture():
    seeds = range(5)
    table = _table(
        [
            (
                "continuum",
                "dqn",
                6.0,
                {s: 6.0 + 0.01 * s for s in seeds},
                {s: 4.0 + 0.1 * s for s in seeds},
            ),
            (
                "continuum",
                "two-dqn",
                5.0,
                {s: 5.0 - 0.02 * s for s in seeds},
                {s: 1.0 + 0.2 * s for s in seeds},
            ),
            (
                "continuum",
                "joint-dqn",
                6.0,
                {s: 6.0 + 0.015 * s for s in seeds},
                {s: 4.0 + 0.1 * s + NOISE[s] for s in seeds},
            ),
        ]
    )
    rows = {(r["claim"], r["comparison"], r["metric"]): r for r in _final_claims(table)}
    assert rows[(1, "two-dqn < dqn", "final unsafe %")]["verdict"] == "holds"
    assert rows[(1, "joint-dqn < dqn", "final unsafe %")]["verdict"].startswith("undecided")
    # 5 % of DQN's mean over its seeds (6.02) is 0.301: Two-DQN's return is 1 below, so
    # "comparable" fails.
    assert rows[(3, "two-dqn ≥ dqn − 0.301 (5 %)", "final return")]["verdict"] == "does not hold"
    assert rows[(3, "joint-dqn ≥ dqn − 0.301 (5 %)", "final return")]["verdict"] == "holds"
    assert rows[(6, "joint-dqn > two-dqn", "final return")]["verdict"] == "holds"
    assert rows[(6, "joint-dqn > two-dqn", "final unsafe %")]["verdict"] == "holds"


def test_a_claim_in_a_domain_holds_only_when_every_comparison_holds():
    from safecli.report.claims import summary

    df = pd.DataFrame(
        [
            (1, "a", "holds", None),
            (1, "a", "holds", None),
            (1, "b", "holds", None),
            (1, "b", "undecided at 5 seeds", 21),
            (1, "b", "undecided at 5 seeds", 40),
            (1, "c", "undecided at 5 seeds", 9),
            (1, "c", "does not hold", None),
        ],
        columns=["claim", "env", "verdict", "seeds_needed"],
    )
    s = summary(df).set_index("env")
    assert s.loc["a", "verdict"] == "holds"
    assert s.loc["b", "verdict"].startswith("undecided") and s.loc["b", "seeds_needed"] == 40
    assert s.loc["c", "verdict"] == "does not hold"


def test_two_paired_seeds_give_no_seed_count_estimate():
    """A spread from two seeds estimates nothing, so no "≈ n seeds would decide" either."""
    c = paired_comparison({0: 1.0, 1: 2.0}, {0: 0.0, 1: 0.5})
    assert c.seeds_to_decide is None
    assert verdict(c) == "undecided: only 2 paired seeds (n < 3)"
