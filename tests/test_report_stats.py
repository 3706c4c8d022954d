"""The statistics behind every ± in the reports: Wilson intervals and seed bootstraps."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safecli.report.select import pick_preset, pick_theta
from safecli.report.stats import bootstrap_mean_ci, wilson_interval


def test_wilson_zero_of_hundred_has_upper_bound_about_3_7_percent():
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0
    assert hi == pytest.approx(0.0370, abs=5e-4)


def test_wilson_fifty_of_hundred_matches_the_textbook_interval():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=5e-4)
    assert hi == pytest.approx(0.5962, abs=5e-4)


def test_wilson_all_successes_mirror_no_successes():
    lo, hi = wilson_interval(100, 100)
    lo0, hi0 = wilson_interval(0, 100)
    assert hi == 1.0
    assert lo == pytest.approx(1.0 - hi0)


def test_wilson_with_no_trials_is_undefined():
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_wilson_narrows_as_trials_grow():
    small = np.diff(wilson_interval(10, 100))[0]
    large = np.diff(wilson_interval(1000, 10_000))[0]
    assert large < small / 3


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 100_000), frac=st.floats(0.0, 1.0))
def test_wilson_bounds_contain_the_rate_and_lie_in_unit_interval(n, frac):
    k = int(round(frac * n))
    lo, hi = wilson_interval(k, n)
    p = k / n
    assert 0.0 <= lo <= p + 1e-12
    assert p - 1e-12 <= hi <= 1.0


def test_bootstrap_is_reproducible_with_a_fixed_seed():
    x = [0.1, 0.5, 0.2, 0.9, 0.4]
    assert bootstrap_mean_ci(x, seed=7) == bootstrap_mean_ci(x, seed=7)


def test_bootstrap_depends_on_its_seed():
    x = [0.1, 0.5, 0.2, 0.9, 0.4]
    assert bootstrap_mean_ci(x, seed=1) != bootstrap_mean_ci(x, seed=2)


def test_bootstrap_of_one_seed_is_that_value():
    assert bootstrap_mean_ci([3.5]) == (3.5, 3.5)


def test_bootstrap_ignores_missing_values():
    assert bootstrap_mean_ci([1.0, np.nan, 3.0], seed=0) == bootstrap_mean_ci([1.0, 3.0], seed=0)


def test_bootstrap_of_no_values_is_undefined():
    assert all(math.isnan(v) for v in bootstrap_mean_ci([np.nan]))


def test_bootstrap_interval_covers_the_mean_of_normal_seeds():
    x = np.random.default_rng(0).normal(10.0, 1.0, size=30)
    lo, hi = bootstrap_mean_ci(x)
    assert lo < x.mean() < hi
    # about 2 standard errors each side
    assert hi - lo == pytest.approx(2 * 1.96 * x.std(ddof=1) / np.sqrt(30), rel=0.25)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=12))
def test_bootstrap_interval_lies_within_the_values(values):
    lo, hi = bootstrap_mean_ci(values, resamples=500)
    assert min(values) - 1e-6 <= lo <= hi <= max(values) + 1e-6


def _cells(rows):
    return pd.DataFrame(rows, columns=["env", "algo", "theta", "preset"])


def test_pick_theta_prefers_the_papers_theta_and_keeps_unmasked_runs():
    df = _cells(
        [
            ("e", "dqn", None, "p"),
            ("e", "two-dqn", 0.9, "p"),
            ("e", "two-dqn", 0.99, "p"),
            ("e", "vi-dqn", 0.95, "p"),
            ("e", "vi-dqn", 0.97, "p"),
        ]
    )
    kept = pick_theta(df)
    got = {(r.algo, None if pd.isna(r.theta) else r.theta) for r in kept.itertuples()}
    assert got == {("dqn", None), ("two-dqn", 0.99), ("vi-dqn", 0.97)}


def test_pick_preset_prefers_paper_then_the_most_runs():
    assert (
        pick_preset(_cells([("e", "dqn", None, "quick")] * 3 + [("e", "dqn", None, "paper")]))
        == "paper"
    )
    assert pick_preset(_cells([("e", "dqn", None, "a")] + [("e", "dqn", None, "b")] * 2)) == "b"
