"""Paired comparisons of two algorithms over seeds, and how many seeds would decide one.

Seed s of every algorithm starts from the same environment stream, so the comparison of
algorithm X with a baseline Y uses the per-seed differences d_s = x_s − y_s over the seeds
both have: their mean with a Student-t interval, and a one-sided paired t test in the
direction that counts as an improvement. The probability of improvement is rliable's
P(X > Y) = (1 / NM) Σ_i Σ_j [x_i > y_j] + ½ [x_i = y_j] over all N × M seed pairs (the
Mann–Whitney U statistic over NM), with a percentile bootstrap interval that resamples
each algorithm's seeds independently (rliable's stratified independent bootstrap).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats as _st

from safecli.report.stats import MIN_SEEDS, t_mean_ci

ALPHA = 0.05  # level of every one-sided test in the reports
POWER = 0.8  # power asked of the seed count that would decide an undecided comparison
MAX_SEEDS = 10_000  # beyond this the answer is "more than 10 000"


@dataclass(frozen=True)
class Paired:
    """X minus Y on seeds both have; ``p_better`` tests "X is better" one-sided."""

    n: int
    diff_mean: float | None
    diff_ci: list[float] | None
    p_better: float | None  # H1: X better than Y (direction set by higher_is_better)
    p_worse: float | None  # H1: X worse than Y
    prob_improvement: float | None
    prob_improvement_ci: list[float] | None
    seeds_to_decide: int | None  # at the observed effect size, POWER at level ALPHA

    def to_dict(self) -> dict:
        return asdict(self)


def probability_of_improvement(x, y, higher_is_better: bool = True) -> float:
    """P(X better than Y) over all seed pairs, ties counting one half (Mann–Whitney U / NM)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if not higher_is_better:
        x, y = -x, -y
    gt = (x[:, None] > y[None, :]).mean()
    eq = (x[:, None] == y[None, :]).mean()
    return float(gt + 0.5 * eq)


def poi_bootstrap_ci(
    x, y, higher_is_better: bool = True, resamples: int = 2000, seed: int = 0
) -> list[float]:
    """95 % percentile bootstrap of the probability of improvement (seeds of X and of Y
    resampled independently)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if not higher_is_better:
        x, y = -x, -y
    rng = np.random.default_rng(seed)
    xb = x[rng.integers(0, len(x), size=(resamples, len(x)))]
    yb = y[rng.integers(0, len(y), size=(resamples, len(y)))]
    gt = (xb[:, :, None] > yb[:, None, :]).mean((1, 2))
    eq = (xb[:, :, None] == yb[:, None, :]).mean((1, 2))
    poi = gt + 0.5 * eq
    return [float(np.quantile(poi, 0.025)), float(np.quantile(poi, 0.975))]


def one_sided_p(d, greater: bool) -> float | None:
    """Paired t test of mean(d) > 0 (``greater``) or < 0; None below ``MIN_SEEDS``.

    With no spread at all the test degenerates: p = 0 if every d lies on the tested side,
    else 1.
    """
    d = np.asarray(d, dtype=float)
    if len(d) < MIN_SEEDS:
        return None
    if np.all(d == d[0]):
        return 0.0 if (d[0] > 0 if greater else d[0] < 0) else 1.0
    res = _st.ttest_1samp(d, 0.0, alternative="greater" if greater else "less")
    return float(res.pvalue)


def seeds_to_decide(effect: float, sd: float, alpha: float = ALPHA, power: float = POWER):
    """Smallest seed count at which a one-sided paired t test at level ``alpha`` detects a
    mean difference ``effect`` with per-seed spread ``sd`` with probability ``power``
    (noncentral t). None where there is no effect to detect (effect 0) or no spread."""
    if not np.isfinite(effect) or not np.isfinite(sd) or effect == 0 or sd <= 0:
        return None
    d = abs(effect) / sd
    lo, hi = MIN_SEEDS, MAX_SEEDS + 1  # no comparison is decided on fewer seeds
    if _power(d, hi, alpha) < power:
        return hi
    while lo < hi:  # power grows with n: bisect for the first n that reaches it
        mid = (lo + hi) // 2
        if _power(d, mid, alpha) >= power:
            hi = mid
        else:
            lo = mid + 1
    return lo


def _power(d: float, n: int, alpha: float) -> float:
    crit = _st.t.ppf(1 - alpha, n - 1)
    return float(_st.nct.sf(crit, n - 1, d * np.sqrt(n)))


def paired_comparison(
    x: dict[int, float],
    y: dict[int, float],
    higher_is_better: bool = True,
    margin: float = 0.0,
) -> Paired:
    """Compare per-seed values ``x`` (seed → value) with the baseline ``y`` on shared seeds.

    ``margin`` > 0 shifts the tests to non-inferiority: "better" then means d > −margin
    (for higher_is_better), "worse" d < −margin. Seeds missing on either side are dropped.
    """
    seeds = sorted(s for s in x if s in y and np.isfinite(x[s]) and np.isfinite(y[s]))
    xs = np.array([x[s] for s in seeds], dtype=float)
    ys = np.array([y[s] for s in seeds], dtype=float)
    d = xs - ys
    n = len(d)
    if n == 0:
        return Paired(0, None, None, None, None, None, None, None)
    sign = 1.0 if higher_is_better else -1.0
    shifted = sign * d + margin  # > 0 is "better" (by more than −margin)
    lo, hi = t_mean_ci(d)
    enough = n >= MIN_SEEDS
    p_b = one_sided_p(shifted, greater=True)
    p_w = one_sided_p(shifted, greater=False)
    sd = float(d.std(ddof=1)) if n > 1 else float("nan")
    return Paired(
        n=n,
        diff_mean=float(d.mean()),
        diff_ci=[lo, hi] if enough else None,
        p_better=p_b,
        p_worse=p_w,
        prob_improvement=probability_of_improvement(xs, ys, higher_is_better),
        prob_improvement_ci=poi_bootstrap_ci(xs, ys, higher_is_better) if enough else None,
        # Below 3 seeds the spread is no estimate, so neither is the seed count it gives.
        seeds_to_decide=seeds_to_decide(float(shifted.mean()), sd) if enough else None,
    )
