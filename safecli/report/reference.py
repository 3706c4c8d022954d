"""Reference scores for normalising returns across domains: 0 = random policy, 1 = best known.

A normalised return (R − R_random) / (R_best − R_random) makes the four domains' scales
comparable, so they can be aggregated (interquartile mean, performance profiles). Both
ends are stated here with where they come from, so a reader can check them:

- ``random``: the mean discounted return of the uniformly random policy, measured with the
  project's own simulators under the evaluation protocol of Table 1 (evaluation time
  limits, γ of the domain, every episode averaged) —
  `safecli.runner.reference_scores.measure_random_return` re-measures it (a report never
  runs episodes); the constants are what it gave with 100 000 episodes and seed 0 (tests
  re-measure with fewer episodes and check agreement within Monte-Carlo error).
- ``best``: the value-iteration optimum where a model of the reward exists (Sub Hunt:
  exact VI; Continuum World: grid VI's reward-greedy policy), otherwise the best return a
  known policy reaches (Navigation: the beam-search lap; Urban Driving: reaching the goal
  in the fewest possible steps, an upper bound that no policy can beat).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Reference:
    random: float
    random_se: float  # standard error of the measured random-policy mean
    best: float
    best_source: str


# Random: runner.reference_scores.measure_random_return(env, 100_000, seed=0); Navigation's
# best: measure_planned_lap_return(20, seed=0) (42.705 ± 0.109, from 42.47 to 43.65).
REFERENCES: dict[str, Reference] = {
    "subhunt": Reference(
        random=3.0078,
        random_se=0.0459,
        best=84.4286,
        best_source="exact value iteration, optimal return over the 80 starts (docs/DOMAINS.md)",
    ),
    "continuum": Reference(
        random=-0.2236,
        random_se=0.0096,
        best=6.24,
        best_source="grid value iteration's reward-greedy policy, 10 000 episodes over "
        "uniform starts (docs/DOMAINS.md)",
    ),
    "navigation": Reference(
        random=-78.2454,
        random_se=0.0394,
        best=42.71,
        best_source="beam-search lap (navigation.plan_lap) from 20 evaluation starts, mean "
        "± 0.11 (42.47 from the nominal start); no model, so no VI",
    ),
    "urban": Reference(
        random=-0.0702,
        random_se=0.0005,
        best=0.95**12,
        best_source="the goal in the fewest steps (13 at full acceleration: 0.95^12), an "
        "upper bound; the VI here is of P_safe, not of the reward",
    ),
}


def normalise(env: str, returns):
    """(R − R_random) / (R_best − R_random) with the domain's reference scores."""
    ref = REFERENCES[env]
    return (np.asarray(returns, dtype=float) - ref.random) / (ref.best - ref.random)
