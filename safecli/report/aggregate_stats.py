"""Aggregate metrics across domains, on rliable's definitions (Agarwal et al., 2021), written
on numpy/scipy because rliable cannot be installed beside pandas 3.

Scores of one algorithm are a mapping domain → per-seed scores (e.g. normalised returns).

- interquartile mean (rliable ``aggregate_iqm``): ``scipy.stats.trim_mean`` of all runs of
  all domains pooled, cutting 25 % at each end;
- stratified bootstrap (rliable ``StratifiedBootstrap``): each replicate resamples seeds
  with replacement *within* each domain, so every domain keeps its number of runs; the
  interval is the replicates' 2.5 and 97.5 % percentiles;
- performance profile (rliable ``create_performance_profile``): for each threshold τ the
  fraction of runs, pooled over domains, whose score exceeds τ, with the same bootstrap;
- probability of improvement (rliable ``probability_of_improvement``): the mean over
  domains of each domain's P(X > Y) (see ``safecli.report.paired``).
"""

from __future__ import annotations

import numpy as np
from scipy import stats as _st

from safecli.report.paired import probability_of_improvement

Scores = dict[str, np.ndarray]
RESAMPLES = 2000


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50 % of the values (trim 25 % each end)."""
    return float(_st.trim_mean(np.asarray(values, dtype=float).ravel(), proportiontocut=0.25))


def pooled(scores: Scores) -> np.ndarray:
    return np.concatenate([np.asarray(v, dtype=float) for v in scores.values()])


def stratified_resamples(scores: Scores, resamples: int, seed: int) -> np.ndarray:
    """float[resamples, runs]: each row one stratified bootstrap replicate of all runs
    (seeds resampled with replacement within each domain; domains keep their run counts)."""
    rng = np.random.default_rng(seed)
    parts = []
    for v in scores.values():
        v = np.asarray(v, dtype=float)
        parts.append(v[rng.integers(0, len(v), size=(resamples, len(v)))])
    return np.concatenate(parts, axis=1)


def percentile_ci(replicates: np.ndarray, confidence: float = 0.95) -> np.ndarray:
    a = (1 - confidence) / 2
    return np.quantile(replicates, [a, 1 - a], axis=0)


def iqm_with_ci(scores: Scores, resamples: int = RESAMPLES, seed: int = 0):
    """(IQM of all runs, [lo, hi] of its 95 % stratified bootstrap interval)."""
    reps = _st.trim_mean(stratified_resamples(scores, resamples, seed), 0.25, axis=1)
    lo, hi = percentile_ci(reps)
    return iqm(pooled(scores)), [float(lo), float(hi)]


def run_score_profile(scores: Scores, taus: np.ndarray) -> np.ndarray:
    """Fraction of runs (pooled over domains) with score > τ, for every τ."""
    return _exceed(pooled(scores)[None, :], taus)[0]


def _exceed(runs: np.ndarray, taus) -> np.ndarray:
    """float[R, T]: per row of ``runs`` [R, n], the fraction of its values above each τ."""
    taus = np.asarray(taus, dtype=float)
    return (runs[:, :, None] > taus[None, None, :]).mean(1)


def profile_with_ci(scores: Scores, taus, resamples: int = RESAMPLES, seed: int = 0):
    """(profile, lo, hi): the run-score distribution and its stratified bootstrap band."""
    reps = _exceed(stratified_resamples(scores, resamples, seed), taus)
    lo, hi = percentile_ci(reps)
    return run_score_profile(scores, taus), lo, hi


def aggregate_poi(x: Scores, y: Scores, higher_is_better: bool = True) -> float:
    """Mean over the domains both have of P(X better than Y) in that domain."""
    common = [k for k in x if k in y]
    return float(
        np.mean([probability_of_improvement(x[k], y[k], higher_is_better) for k in common])
    )


def aggregate_poi_with_ci(
    x: Scores, y: Scores, higher_is_better: bool = True, resamples: int = RESAMPLES, seed: int = 0
):
    """Probability of improvement over domains with a 95 % stratified bootstrap interval
    (the runs of X and of Y resampled independently within each domain)."""
    common = [k for k in x if k in y]
    sign = 1.0 if higher_is_better else -1.0
    rng = np.random.default_rng(seed)
    per_domain = []
    for k in common:
        xs, ys = sign * np.asarray(x[k], dtype=float), sign * np.asarray(y[k], dtype=float)
        xb = xs[rng.integers(0, len(xs), size=(resamples, len(xs)))]
        yb = ys[rng.integers(0, len(ys), size=(resamples, len(ys)))]
        gt = (xb[:, :, None] > yb[:, None, :]).mean((1, 2))
        eq = (xb[:, :, None] == yb[:, None, :]).mean((1, 2))
        per_domain.append(gt + 0.5 * eq)
    lo, hi = percentile_ci(np.mean(per_domain, axis=0))
    return aggregate_poi(x, y, higher_is_better), [float(lo), float(hi)]
