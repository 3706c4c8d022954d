"""Batched evaluation of a frozen policy: all episodes in one simulator, one policy call
per step over every episode still running.

Finished rows leave the batch at once (`BatchedSim.take`), so long tails cost little.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from safecli.agents.loop import summarise_episodes
from safecli.core import timing
from safecli.domains.base import DomainSpec, RowRNG

Policy = Callable[[np.ndarray, dict], tuple[np.ndarray, dict]]


def evaluate(
    domain: DomainSpec,
    policy: Policy,
    episodes: int,
    seed: np.random.SeedSequence | int,
    *,
    gamma: float,
    options: dict | None = None,
) -> dict:
    """Run ``episodes`` episodes of ``policy`` with evaluation time limits; summarise them.

    ``policy(obs[B, d], state) → (actions[B], info)``, where ``info`` may hold per-row
    ``fallback`` (bool) and ``removed`` (int) mask statistics. A policy with per-episode
    state (a risk budget, `runner.policies.Deployment`) also has ``begin(rows)``, called
    once, and ``keep(rows)``, called with the rows that stay whenever episodes end.
    """
    t0 = timing.now()
    sim = domain.make_sim(episodes, evaluation=True, **(options or {}))
    rng = RowRNG(np.random.default_rng(seed), episodes)
    sim.reset(rng)
    live = np.arange(episodes)  # episode index of each simulator row
    returns = np.zeros(episodes)
    discount = np.ones(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    outcomes = np.zeros(episodes, dtype=np.int64)
    mask_steps = mask_fallbacks = mask_removed = 0
    if hasattr(policy, "begin"):
        policy.begin(episodes)
    loop_steps = 0
    while len(live):
        loop_steps += 1
        actions, info = policy(sim.observe(), sim.state)
        if "fallback" in info:
            mask_steps += len(live)
            mask_fallbacks += int(np.sum(info["fallback"]))
            mask_removed += int(np.sum(info["removed"]))
        result = sim.step(actions, rng)
        returns[live] += discount[live] * result.reward
        discount[live] *= gamma
        lengths[live] += 1
        done = result.done
        outcomes[live[done]] = result.outcome[done]
        if done.any():
            rows = np.flatnonzero(~done)
            sim, rng, live = sim.take(rows), rng.take(rows), live[rows]
            if hasattr(policy, "keep"):
                policy.keep(rows)
    timing.TOTALS.add_eval(timing.elapsed(t0))
    timing.TOTALS.eval_calls += 1
    timing.TOTALS.eval_episodes += episodes
    timing.TOTALS.eval_loop_steps += loop_steps
    timing.TOTALS.eval_episode_steps += int(lengths.sum())
    return summarise_episodes(
        outcomes,
        returns,
        lengths,
        mask_fallbacks=mask_fallbacks if mask_steps else None,
        mask_removed=mask_removed if mask_steps else None,
        mask_steps=mask_steps,
    )
