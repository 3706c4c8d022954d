"""Domains: batched numpy simulators, their gymnasium environments, and the registry.

Importing this package registers every environment with gymnasium under ``safecli/…``
(``import safecli`` does it too, before or after ``import gymnasium``: `safecli.gym_hook`);
``gym.make("safecli:safecli/SubHunt-v0")`` imports it for you. A domain's training time
limit is the spec's ``max_episode_steps`` (gymnasium's ``TimeLimit``; ``make_vec`` hands it
to the batched simulator), so ``gym.make(id, max_episode_steps=N)`` overrides it.
"""

from __future__ import annotations

import gymnasium as gym

from safecli.domains.base import (
    GOAL,
    OUTCOME_LABELS,
    OUTCOME_NAMES,
    RUNNING,
    STARTED_TERMINAL,
    TIMEOUT,
    UNSAFE,
    BatchedSim,
    DomainSpec,
    RowRNG,
    StepResult,
)
from safecli.domains.registry import DOMAINS, get_domain

__all__ = [
    "DOMAINS",
    "GOAL",
    "OUTCOME_LABELS",
    "OUTCOME_NAMES",
    "RUNNING",
    "STARTED_TERMINAL",
    "TIMEOUT",
    "UNSAFE",
    "BatchedSim",
    "DomainSpec",
    "RowRNG",
    "StepResult",
    "get_domain",
]


def _register_all() -> None:
    for spec in DOMAINS.values():
        if spec.gym_id not in gym.registry:
            gym.register(
                id=spec.gym_id,
                entry_point="safecli.domains.gym_env:SafeCLIEnv",
                # gym.make_vec(id, num_envs=N) steps one batched simulator of N rows.
                vector_entry_point="safecli.domains.vector_env:SafeCLIVectorEnv",
                max_episode_steps=spec.train_max_steps,
                kwargs={"sim_cls": spec.sim_path, **spec.default_options},
            )


_register_all()
