"""Reference scores for normalising returns across domains: 0 = random policy, 1 = best known.

A normalised return (R − R_random) / (R_best − R_random) makes the four domains' scales
comparable, so they can be aggregated (interquartile mean, performance profiles). Both
ends are stated here with where they come from, so a reader can check them:

- ``random``: the mean discounted return of the uniformly random policy, measured with the
  project's own simulators under the evaluation protocol of Table 1 (evaluation time
  limits, γ of the domain, every episode averaged) — ``measure_random_return`` re-measures
  it; the constants are what it gave with 100 000 episodes and seed 0 (tests re-measure
  with fewer episodes and check agreement within Monte-Carlo error).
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


# Random: measure_random_return(env, 100_000, seed=0); Navigation's best:
# measure_planned_lap_return(20, seed=0) (42.705 ± 0.109, from 42.47 to 43.65).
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


def random_policy(n_actions: int, seed: int):
    """A uniformly random policy in the evaluation's ``policy(obs, state)`` form."""
    rng = np.random.default_rng(seed)

    def act(obs: np.ndarray, state: dict) -> tuple[np.ndarray, dict]:
        return rng.integers(0, n_actions, size=len(obs)), {}

    return act


def measure_random_return(env: str, episodes: int = 100_000, seed: int = 0) -> tuple[float, float]:
    """Mean discounted return of the uniformly random policy and its standard error."""
    from safecli.domains.registry import get_domain
    from safecli.runner.evaluation import evaluate

    domain = get_domain(env)
    policy = random_policy(domain.sim_cls.n_actions, seed + 1)
    res = evaluate(domain, policy, episodes, np.random.SeedSequence([seed, 7]), gamma=domain.gamma)
    se = (res["return_std"] or 0.0) / np.sqrt(res["episodes"])
    return float(res["return_mean"]), float(se)


def measure_planned_lap_return(starts: int = 20, seed: int = 0) -> tuple[float, float]:
    """Navigation's best known return: the beam-search lap (``navigation.plan_lap``) planned
    from each of ``starts`` evaluation start states; (mean, standard error)."""
    from safecli.domains.base import RowRNG
    from safecli.domains.navigation import NavigationSim, plan_lap

    sim = NavigationSim(starts, 100)
    sim.reset(RowRNG(np.random.default_rng(seed), starts))
    rets = np.array(
        [
            plan_lap(float(sim.state["pos"][i, 1]), float(sim.state["theta"][i]))[1]
            for i in range(starts)
        ]
    )
    se = float(rets.std(ddof=1) / np.sqrt(starts)) if starts > 1 else 0.0
    return float(rets.mean()), se


def normalise(env: str, returns):
    """(R − R_random) / (R_best − R_random) with the domain's reference scores."""
    ref = REFERENCES[env]
    return (np.asarray(returns, dtype=float) - ref.random) / (ref.best - ref.random)
