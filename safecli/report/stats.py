"""Statistics a reader can trust: Wilson intervals for rates, bootstrap intervals over seeds.

Every ± in the reports is one of these two, and the reports say which.
"""

from __future__ import annotations

import numpy as np
from scipy import stats as _st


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


def bootstrap_mean_ci(
    values, confidence: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over seeds (reproducible: fixed seed).

    With one value the interval is that value (no spread can be estimated from one seed).
    """
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    if len(x) == 0:
        return (float("nan"), float("nan"))
    if len(x) == 1:
        return (float(x[0]), float(x[0]))
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(1)
    alpha = (1 - confidence) / 2
    return (float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha)))
