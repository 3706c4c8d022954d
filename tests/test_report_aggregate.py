"""Aggregates across domains on rliable's definitions, checked by hand on a small fixture;
reference scores re-measured with the simulators."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from safecli.report import aggregate_stats as ag
from safecli.report.aggregate import aggregate_frame, scores_by_algo
from safecli.report.reference import REFERENCES, normalise
from safecli.runner.reference_scores import measure_random_return

# Two domains, four runs each.
A = {"d1": np.array([0.0, 1.0, 2.0, 3.0]), "d2": np.array([4.0, 5.0, 6.0, 7.0])}
B = {"d1": np.array([0.5, 0.5, 0.5, 0.5]), "d2": np.array([4.0, 4.0, 8.0, 8.0])}


def test_iqm_by_hand_and_as_rliables_trimmed_mean():
    # pooled 0..7; the middle 50 % is 2, 3, 4, 5
    assert ag.iqm(ag.pooled(A)) == pytest.approx(3.5)
    # rliable: aggregate_iqm = scipy.stats.trim_mean(scores, proportiontocut=0.25, axis=None)
    flat = np.stack([A["d1"], A["d2"]], axis=1)  # runs × tasks, as rliable stores them
    assert ag.iqm(ag.pooled(A)) == pytest.approx(stats.trim_mean(flat, 0.25, axis=None))


def test_stratified_bootstrap_resamples_within_each_domain():
    reps = ag.stratified_resamples(A, resamples=200, seed=0)
    assert reps.shape == (200, 8)
    assert np.isin(reps[:, :4], A["d1"]).all() and np.isin(reps[:, 4:], A["d2"]).all()


def test_iqm_interval_contains_the_estimate_and_collapses_without_spread():
    est, (lo, hi) = ag.iqm_with_ci(A)
    assert lo <= est <= hi
    flat = {"d1": np.full(4, 0.3), "d2": np.full(5, 0.3)}
    assert ag.iqm_with_ci(flat) == (pytest.approx(0.3), [pytest.approx(0.3), pytest.approx(0.3)])


def test_performance_profile_by_hand():
    taus = np.array([-1.0, 0.5, 3.5, 7.0])
    # runs above τ: all 8; 7 (not 0); 4 (4..7); none
    assert ag.run_score_profile(A, taus) == pytest.approx([1.0, 7 / 8, 0.5, 0.0])
    prof, lo, hi = ag.profile_with_ci(A, taus, resamples=500)
    assert (lo <= prof + 1e-12).all() and (prof <= hi + 1e-12).all()


def test_aggregate_probability_of_improvement_by_hand():
    # d1: A beats 0.5 with 1, 2, 3: 12/16 = 0.75. d2: 4 ties twice (1), 5, 6, 7 beat the
    # two 4s (6), 8 is never beaten: (1 + 6) / 16 = 7/16. Mean: (0.75 + 0.4375) / 2
    assert ag.aggregate_poi(A, B) == pytest.approx((0.75 + 7 / 16) / 2)
    est, (lo, hi) = ag.aggregate_poi_with_ci(A, B, resamples=500)
    assert est == pytest.approx((0.75 + 7 / 16) / 2) and lo <= est <= hi


def test_normalised_return_is_zero_at_random_and_one_at_best():
    for env, ref in REFERENCES.items():
        assert normalise(env, [ref.random, ref.best]) == pytest.approx([0.0, 1.0])


@pytest.mark.parametrize("env", ["continuum", "navigation", "subhunt", "urban"])
def test_random_policy_reference_is_reproduced_by_the_simulator(env):
    mean, se = measure_random_return(env, episodes=2000, seed=11)
    ref = REFERENCES[env]
    assert abs(mean - ref.random) < 4 * np.hypot(se, ref.random_se)


def test_navigation_best_is_reproduced_by_the_planner():
    from safecli.runner.reference_scores import measure_planned_lap_return

    mean, _ = measure_planned_lap_return(starts=2, seed=0)
    assert 42.4 <= mean <= 43.7  # the range the 20 planned laps spanned
    assert REFERENCES["navigation"].best == pytest.approx(42.71, abs=0.01)


def test_aggregate_frame_from_a_table_fixture():
    seeds = range(3)
    sub = REFERENCES["subhunt"]
    best_seeds = {s: sub.best for s in seeds}
    table = pd.DataFrame(
        [
            ("paper", "subhunt", "dqn", {s: sub.random for s in seeds}, {s: 10.0 for s in seeds}),
            ("paper", "subhunt", "two-dqn", best_seeds, {s: 0.0 for s in seeds}),
        ],
        columns=["preset", "env", "algo", "seed_returns", "seed_unsafe_pct"],
    )
    _, scores = scores_by_algo(table)
    assert scores["dqn"]["return"]["subhunt"] == pytest.approx([0, 0, 0])
    assert scores["dqn"]["safe"]["subhunt"] == pytest.approx([0.9, 0.9, 0.9])
    _, df = aggregate_frame(table)
    two = df.set_index("algo").loc["two-dqn"]
    assert two["return_iqm"] == pytest.approx(1.0) and two["safe_iqm"] == pytest.approx(1.0)
    assert two["return_poi_dqn"] == 1.0 and two["safe_poi_dqn"] == 1.0
