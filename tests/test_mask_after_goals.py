"""`mask_after_goals`: Joint-DQN acts unmasked for a seed until its G-th training goal.

Tiny Sub Hunt runs at θ = 0.9, where seeds 3, 7 and 11 reach the goal a different number
of times in the budget (tests/test_nstep.py uses the same seeds), so the gate opens for
some seeds of one batch and not for others.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from safecli.config import ConfigError, load_experiments
from tests.tiny_runs import tiny_trainer

SEEDS = [3, 7, 11]


def _trainer(seeds, tiny_config, after):
    train = {"train_steps": 250, "checkpoint_every": 125, "learning_starts": 50}
    knobs = {"mask_after_goals": after}
    return tiny_trainer(tiny_config, "subhunt", "joint-dqn", seeds, 0.9, train=train, knobs=knobs)


def _train_recording(seeds, tiny_config, after):
    """Train; return the trainer and, per act, (goals before it, allowed, fallback)."""
    trainer = _trainer(seeds, tiny_config, after)
    acts = []
    act = trainer.act

    def recording(stage, step, obs, epsilon):
        goals = trainer.goals_reached.copy()
        result = act(stage, step, obs, epsilon)
        acts.append((goals, np.asarray(result.allowed).copy(), np.asarray(result.fallback)))
        return result

    trainer.act = recording
    trainer.train(lambda ck: None)
    return trainer, acts


def test_every_action_is_a_candidate_until_the_seeds_goal(tiny_config):
    trainer, acts = _train_recording(SEEDS, tiny_config, after=1)
    goals = trainer.goals_reached
    assert (goals >= 1).any() and (goals < 1).any()  # the gate is mixed in this batch
    for before, allowed, fallback in acts:
        closed = before < 1
        assert allowed[closed].all() and not fallback[closed].any()
    # Once open, the mask applies again: some later decision of an opened seed is masked.
    opened = [(b >= 1) for b, _, _ in acts]
    masked_after = [(~a.all(axis=-1)) & o for o, (_, a, _) in zip(opened, acts, strict=True)]
    assert np.any(masked_after)


def test_the_switch_changes_a_seed_that_has_not_found_the_goal(tiny_config):
    gated, _ = _train_recording(SEEDS, tiny_config, after=1)
    closed = int(np.flatnonzero(gated.goals_reached < 1)[0])
    paper, acts = _train_recording([SEEDS[closed]], tiny_config, after=0)
    assert any(not a.all() for _, a, _ in acts)  # the paper's β schedule masked something
    assert not torch.equal(gated.q.online.flat[closed], paper.q.online.flat[0])


def test_per_seed_exact_with_the_gate_mixed(tiny_config):
    batched, _ = _train_recording(SEEDS, tiny_config, after=1)
    for i, seed in enumerate(SEEDS):
        alone, _ = _train_recording([seed], tiny_config, after=1)
        assert alone.goals_reached[0] == batched.goals_reached[i]
        assert torch.equal(batched.q.online.flat[i], alone.q.online.flat[0])
        assert torch.equal(batched.p.online.flat[i], alone.p.online.flat[0])


def test_a_negative_count_is_refused(tiny_config):
    exp = load_experiments(tiny_config)
    algo = exp.algo_settings("subhunt", "joint-dqn", "tiny")
    with pytest.raises(ConfigError, match="mask_after_goals"):
        dataclasses.replace(algo, mask_after_goals=-1).validate("algos.joint-dqn")
