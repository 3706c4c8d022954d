"""Measuring the reference scores of `safecli.report.reference` (0 = random, 1 = best known).

The report holds the measured constants; measuring them means running episodes, which is
the runner's job: the uniformly random policy under Table 1's evaluation protocol, and
Navigation's beam-search lap.
"""

from __future__ import annotations

import numpy as np

from safecli.core.seeding import Stream, stream_seed
from safecli.domains.base import RowRNG
from safecli.domains.registry import get_domain
from safecli.runner.evaluation import evaluate


def random_policy(n_actions: int, seed: int):
    """A uniformly random policy in the evaluation's ``policy(obs, state)`` form."""
    rng = np.random.default_rng(seed)

    def act(obs: np.ndarray, state: dict) -> tuple[np.ndarray, dict]:
        return rng.integers(0, n_actions, size=len(obs)), {}

    return act


def measure_random_return(env: str, episodes: int = 100_000, seed: int = 0) -> tuple[float, float]:
    """Mean discounted return of the uniformly random policy and its standard error."""
    domain = get_domain(env)
    policy = random_policy(domain.sim_cls.n_actions, seed + 1)
    res = evaluate(
        domain, policy, episodes, stream_seed(seed, Stream.RANDOM_REFERENCE), gamma=domain.gamma
    )
    se = (res["return_std"] or 0.0) / np.sqrt(res["episodes"])
    return float(res["return_mean"]), float(se)


def measure_planned_lap_return(starts: int = 20, seed: int = 0) -> tuple[float, float]:
    """Navigation's best known return: the beam-search lap (``navigation.plan_lap``) planned
    from each of ``starts`` evaluation start states; (mean, standard error)."""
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
