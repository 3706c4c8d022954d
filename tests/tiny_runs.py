"""Tiny in-process trainers for the tests that look inside training: one cell of the
tiny experiments.toml, with the test's budget and knobs on top, built the way the runner
builds it."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from safecli.algorithms import get_algorithm
from safecli.config import load_experiments
from safecli.domains import get_domain


def tiny_trainer(
    config: Path,
    env: str,
    algo: str,
    seeds: list[int],
    theta: float | None = None,
    *,
    train: dict[str, Any] | None = None,
    knobs: dict[str, Any] | None = None,
    **trainer_options: Any,
):
    """An untrained trainer for ``seeds``; ``train`` and ``knobs`` replace fields of the
    cell's TrainSettings and AlgoSettings, ``trainer_options`` go to its constructor (for
    example VI-DQN's ``mask_source``)."""
    torch.set_num_threads(1)  # the batching tests compare bits, so one thread everywhere
    exp = load_experiments(config)
    hp = dataclasses.replace(exp.train_settings(env, "tiny"), **(train or {}))
    algo_s = dataclasses.replace(exp.algo_settings(env, algo, "tiny"), **(knobs or {}))
    return get_algorithm(algo).trainer_cls(
        get_domain(env), hp, algo_s, theta, seeds, **trainer_options
    )


def trained_with_rollouts(trainer):
    """Train to the end; return the trainer and each checkpoint's rollout summary."""
    log = []
    trainer.train(lambda ck: log.append(ck.rollout))
    return trainer, log
