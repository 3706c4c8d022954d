"""Seed-batched training gives each seed exactly the numbers it gets trained alone, and
masked DQN with θ = 0 acts exactly like DQN."""

import dataclasses

import numpy as np
import pytest
import torch

from safecli.agents.registry import TRAINERS
from safecli.config import load_experiments
from safecli.domains import get_domain
from tests.tiny_runs import tiny_trainer, trained_with_rollouts


def _train(algo, seeds, tiny_config, theta=None, steps=300):
    train = {"train_steps": steps, "checkpoint_every": 100, "learning_starts": 50}
    knobs = {"stage1_steps": 200}
    trainer = tiny_trainer(tiny_config, "continuum", algo, seeds, theta, train=train, knobs=knobs)
    return trained_with_rollouts(trainer)


def _params(trainer, learner, i):
    net = getattr(trainer, learner).online
    return [p.detach()[i].clone() for p in net.parameters()]


@pytest.mark.parametrize("algo,theta", [("dqn", None), ("two-dqn", 0.9), ("joint-dqn", 0.9)])
def test_batched_seed_equals_seed_trained_alone(algo, theta, tiny_config):
    batched, blog = _train(algo, [3, 7, 11], tiny_config, theta)
    alone, alog = _train(algo, [7], tiny_config, theta)
    for a, b in zip(_params(batched, "q", 1), _params(alone, "q", 0), strict=True):
        assert torch.equal(a, b)
    for ck_b, ck_a in zip(blog, alog, strict=True):
        assert ck_b[1] == ck_a[0]


def test_masked_dqn_with_theta_zero_acts_like_dqn(tiny_config):
    # VI-DQN with a mask source that allows everything at θ = 0 is masked DQN at θ = 0.
    class AnyMask:
        def p_safe(self, state):
            return np.full((len(state["pos"]), 4), 0.5)

    exp = load_experiments(tiny_config)
    train = dataclasses.replace(
        exp.train_settings("continuum", "tiny"),
        train_steps=300,
        learning_starts=50,
        checkpoint_every=100,
    )
    domain = get_domain("continuum")
    torch.set_num_threads(1)
    dqn = TRAINERS["dqn"](domain, train, exp.algo_settings("continuum", "dqn", "tiny"), None, [5])
    vi = TRAINERS["vi-dqn"](
        domain,
        train,
        exp.algo_settings("continuum", "vi-dqn", "tiny"),
        0.0,
        [5],
        mask_source=AnyMask(),
    )
    dqn.train(lambda ck: None)
    vi.train(lambda ck: None)
    assert torch.equal(dqn.replay.field("actions"), vi.replay.field("actions"))
    assert torch.equal(dqn.replay.field("obs"), vi.replay.field("obs"))
