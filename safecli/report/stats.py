"""Statistics a reader can trust: Wilson intervals for pooled rates, Student-t intervals for
means over seeds.

Every ± in the reports is one of these, and the reports say which (``MEAN_CI_LABEL``,
``WILSON_LABEL``). The mean over seeds gets a Student-t interval because it reaches its
nominal coverage where the percentile bootstrap does not: simulated at 5 seeds, the
bootstrap covered the true mean 84 % of the time on normal data, the t interval 95 %
(``tests/test_report_coverage.py``). The t interval stays within 2 points of 95 % for
skewness up to about 1 (gamma, shape 4: 93.3 / 93.6 / 94.1 % at 5 / 10 / 20 seeds) and
undercovers more skewed data (exponential: 88.2 / 90.0 / 91.9 %); a bootstrap-t does not
repair that at 5 seeds (92.3 %, at 1.5× the width). Where one seed in five fails the data
are that skewed, so Table 1's JSON keeps every seed's value (``seed_returns``,
``seed_unsafe_pct``) for a reader to look at. Below ``MIN_SEEDS`` no interval is given at
all ("n < 3").
"""

from __future__ import annotations

import numpy as np
from scipy import stats as _st

MIN_SEEDS = 3  # fewer seeds: no interval (a t interval from 2 values is ±6.4 s / √2 wide)
MEAN_CI_METHOD = "student-t"
MEAN_CI_LABEL = (
    "95 % Student-t interval of the mean over seeds (rates: clipped to [0, 100] %; "
    "none below 3 seeds: n < 3)"
)
RATE_BOUNDS = (0.0, 1.0)
WILSON_LABEL = "95 % Wilson score interval of the rate pooled over seeds"
TOO_FEW = "n < 3"


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial rate (0 of 100 → upper ≈ 3.7 %)."""
    if n <= 0:
        return (float("nan"), float("nan"))
    z = float(_st.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At k = 0 (k = n) the bound is 0 (1) exactly; rounding would leave ±1e-18 otherwise.
    lo = 0.0 if successes <= 0 else max(0.0, float(centre - half))
    hi = 1.0 if successes >= n else min(1.0, float(centre + half))
    return (lo, hi)


def _clean(values) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64).ravel()
    return x[~np.isnan(x)]


def t_mean_ci(
    values, confidence: float = 0.95, bounds: tuple[float, float] | None = None
) -> tuple[float, float]:
    """Student-t interval of the mean over seeds; (nan, nan) below ``MIN_SEEDS`` values.

    Seeds with identical values give a zero-width interval at that value. ``bounds`` clips
    the interval to the range the mean can take (a rate's [0, 1]): the true mean lies in
    that range, so clipping never loses coverage, it only drops impossible values.
    """
    x = _clean(values)
    if len(x) < MIN_SEEDS:
        return (float("nan"), float("nan"))
    mean = float(x.mean())
    half = float(_st.t.ppf(0.5 + confidence / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    lo, hi = mean - half, mean + half
    if bounds is not None:
        lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
    return (lo, hi)


def mean_ci(values, bounds: tuple[float, float] | None = None) -> list[float] | None:
    """The reports' interval of a mean over seeds as a list, or None below 3 seeds."""
    lo, hi = t_mean_ci(values, bounds=bounds)
    return None if np.isnan(lo) else [lo, hi]


def bootstrap_mean_ci(
    values, confidence: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (reproducible: fixed seed).

    Not used for means over seeds any more (it undercovers at 5 seeds: see the module
    docstring); kept for callers that bootstrap many values. One value gives that value.
    """
    x = _clean(values)
    if len(x) == 0:
        return (float("nan"), float("nan"))
    if len(x) == 1:
        return (float(x[0]), float(x[0]))
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(1)
    alpha = (1 - confidence) / 2
    return (float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha)))
