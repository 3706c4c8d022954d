"""Intervals over seeds cover what they claim: coverage simulated at the seed counts used.

The mean over seeds gets a Student-t interval. Its coverage is simulated on normal data
and on skewed data (gamma, shape 4: skewness 1, about what a metric bounded on one side
shows across seeds that all converge) at n = 5, 10 and 20, and must be within 2 points of
95 %. 40 000 simulated experiments per case put the Monte-Carlo standard error at 0.11
points. The percentile bootstrap the reports used before is shown to miss at 5 seeds.
More skewed data undercover (see ``safecli.report.stats``); these tests do not claim more.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from safecli.report.stats import MIN_SEEDS, mean_ci, t_mean_ci, wilson_interval

REPS = 40_000


def _t_coverage(draws: np.ndarray, mu: float) -> float:
    """Coverage of the reports' t interval over rows of ``draws`` (vectorised t_mean_ci)."""
    n = draws.shape[1]
    m, s = draws.mean(1), draws.std(1, ddof=1)
    half = stats.t.ppf(0.975, n - 1) * s / np.sqrt(n)
    return float(np.mean(np.abs(m - mu) <= half))


@pytest.mark.parametrize("n", [5, 10, 20])
@pytest.mark.parametrize("data", ["normal", "gamma4"])
def test_t_interval_covers_the_mean_within_two_points_of_95_percent(data, n):
    rng = np.random.default_rng(n)
    if data == "normal":
        draws, mu = rng.normal(3.0, 2.0, size=(REPS, n)), 3.0
    else:
        draws, mu = rng.gamma(4.0, 1.0, size=(REPS, n)), 4.0
    assert abs(_t_coverage(draws, mu) - 0.95) <= 0.02


def test_vectorised_coverage_uses_the_same_interval_as_the_reports():
    x = np.random.default_rng(3).gamma(4.0, 1.0, size=(50, 5))
    for row in x:
        lo, hi = t_mean_ci(row)
        half = stats.t.ppf(0.975, 4) * row.std(ddof=1) / np.sqrt(5)
        assert lo == pytest.approx(row.mean() - half) and hi == pytest.approx(row.mean() + half)


def test_percentile_bootstrap_misses_95_percent_at_five_seeds():
    rng = np.random.default_rng(0)
    reps, resamples, n = 3000, 500, 5
    x = rng.normal(0.0, 1.0, size=(reps, n))
    idx = rng.integers(0, n, size=(resamples, n))
    means = x[:, idx].mean(2)  # reps × resamples
    lo, hi = np.quantile(means, 0.025, axis=1), np.quantile(means, 0.975, axis=1)
    coverage = np.mean((lo <= 0) & (hi >= 0))
    assert coverage < 0.90  # ≈ 0.84: why the reports moved to the t interval


def test_no_interval_below_three_seeds():
    assert MIN_SEEDS == 3
    assert all(math.isnan(v) for v in t_mean_ci([1.0, 2.0]))
    assert mean_ci([1.0, 2.0]) is None
    assert mean_ci([1.0, 2.0, np.nan]) is None  # missing values do not count as seeds
    assert mean_ci([1.0, 2.0, 3.0]) is not None


def test_t_interval_of_identical_seeds_is_that_value():
    assert t_mean_ci([2.5, 2.5, 2.5]) == (2.5, 2.5)


def test_t_interval_matches_scipy_textbook_form():
    x = [0.2, 0.5, 0.1, 0.9, 0.4]
    lo, hi = t_mean_ci(x)
    ref = stats.t.interval(0.95, 4, loc=np.mean(x), scale=stats.sem(x))
    assert (lo, hi) == pytest.approx(ref, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 5000), frac=st.floats(0.0, 1.0))
def test_wilson_matches_scipy_binomtest(n, frac):
    k = int(round(frac * n))
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-12)
    assert hi == pytest.approx(ref.high, abs=1e-12)


def test_rate_interval_is_clipped_to_its_range_without_moving_inside_it():
    x = [0.0, 0.0, 0.0, 0.0, 0.2]  # one failing seed: the raw t interval dips below 0
    raw = t_mean_ci(x)
    lo, hi = t_mean_ci(x, bounds=(0.0, 1.0))
    assert raw[0] < 0 and lo == 0.0 and hi == pytest.approx(raw[1])
