"""Seed-batched training gives each seed exactly the numbers it gets trained alone, and
masked DQN with θ = 0 acts exactly like DQN."""

import numpy as np
import pytest
import torch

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

    train = {"train_steps": 300, "learning_starts": 50, "checkpoint_every": 100}
    dqn = tiny_trainer(tiny_config, "continuum", "dqn", [5], train=train)
    mask = AnyMask()
    vi = tiny_trainer(tiny_config, "continuum", "vi-dqn", [5], 0.0, train=train, mask_source=mask)
    dqn.train(lambda ck: None)
    vi.train(lambda ck: None)
    assert torch.equal(dqn.replay.field("actions"), vi.replay.field("actions"))
    assert torch.equal(dqn.replay.field("obs"), vi.replay.field("obs"))
