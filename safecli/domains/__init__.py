"""Domains: batched numpy simulators, their gymnasium environments, and the registry.

Importing this package registers every environment with gymnasium under ``safecli/…``;
without importing it first, ``gym.make("safecli:safecli/SubHunt-v0")`` imports it for you.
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
                kwargs={
                    "sim_cls": spec.sim_path,
                    "max_steps": spec.train_max_steps,
                    **spec.default_options,
                },
            )


_register_all()
