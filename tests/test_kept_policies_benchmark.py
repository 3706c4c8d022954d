"""Kept policies of the benchmark's methods: Lagrangian DQN keeps its cost critic and λ (its
policy is greedy on ``Q_r − λ·Q_c``), a dueling head keeps its ``[V, A]`` layout, and the
deploy shield keeps its P_safe. Each loaded file acts exactly as the trainer's deployed
policy on the final evaluation's stream."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from safecli.domains import get_domain
from safecli.runner import policies
from safecli.runner.evaluation import evaluate
from tests.tiny_runs import tiny_trainer

ENV = "navigation"  # unsafe outcomes come early, so λ leaves 0 within the tiny budget


def _trained(tiny_config, algo, theta=None, train_knobs=None, **knobs):
    train = {
        "train_steps": 300,
        "checkpoint_every": 300,
        "learning_starts": 50,
        "target_update": 50,
    }
    train.update(train_knobs or {})
    knobs = {"stage1_steps": 200, **knobs}
    trainer = tiny_trainer(tiny_config, ENV, algo, [3, 8], theta, train=train, knobs=knobs)
    trainer.train(lambda ck: None)
    return trainer


def _kept(trainer, algo, theta, i, tmp_path):
    spec = SimpleNamespace(
        env=ENV, algo=algo, theta=theta, train=SimpleNamespace(options={}), config_hash="h"
    )
    path = policies.policy_path(tmp_path, 10 + i)
    policies.save(path, policies.policy_state(trainer, i, spec, 10 + i, trainer.seeds[i]))
    return policies.load_policy(path)


def _same_evaluation(trainer, policy, i):
    domain = get_domain(ENV)
    stream = np.random.SeedSequence([trainer.seeds[i], 2])  # the final evaluation's
    a = evaluate(domain, lambda o, s: trainer.deployed_policy(i, o, s), 60, stream,
                 gamma=trainer.gamma)  # fmt: skip
    b = evaluate(domain, policy, 60, np.random.SeedSequence([trainer.seeds[i], 2]),
                 gamma=trainer.gamma)  # fmt: skip
    for k in ("goal", "unsafe", "timeout", "return_mean", "steps_mean"):
        assert a[k] == b[k], k


def test_lagrangian_dqn_keeps_its_cost_critic_and_multiplier(tiny_config, tmp_path):
    trainer = _trained(tiny_config, "lagrangian-dqn", budget=0.0, lagrange_lr=20.0)
    many = np.random.default_rng(0).uniform(-1, 1, (2000, trainer.obs_dim)).astype(np.float32)
    for i in range(2):
        policy = _kept(trainer, "lagrangian-dqn", None, i, tmp_path)
        assert policy.lam_q == trainer.lam_q()[i] > 0 and not policy.masked
        deployed = trainer.deployed_policy(i, many, trainer.sim.state)[0]
        assert np.array_equal(policy.act(many), deployed)
        # λ changes the action somewhere: a file keeping Q_r alone would act otherwise.
        assert (policy.q_values(many).argmax(-1) != deployed).any()
        _same_evaluation(trainer, policy, i)


def test_a_dueling_head_is_kept_as_q_values(tiny_config, tmp_path):
    trainer = _trained(tiny_config, "dqn", train_knobs={"dueling": True})
    obs = trainer.sim.observe()
    policy = _kept(trainer, "dqn", None, 1, tmp_path)
    expected = trainer.q.values(torch.from_numpy(obs)[None], slice(1, 2))[0].numpy()
    assert policy.q_values(obs).shape == expected.shape  # [B, A], not the raw [B, 1 + A]
    np.testing.assert_array_equal(policy.q_values(obs), expected)
    _same_evaluation(trainer, policy, 1)


@pytest.mark.parametrize("theta", [0.9])
def test_deploy_shield_keeps_its_mask(tiny_config, tmp_path, theta):
    trainer = _trained(tiny_config, "deploy-shield", theta)
    policy = _kept(trainer, "deploy-shield", theta, 0, tmp_path)
    assert policy.mask == "network" and policy.theta == theta
    _same_evaluation(trainer, policy, 0)
