"""n-step returns: the sampled view against a brute-force walk over the stored episodes,
n = 1 untouched, and seed batching exact with n-step reward and P_safe learners."""

import numpy as np
import pytest
import torch

from safecli.agents.nstep import n_step_view
from safecli.agents.replay import StackedReplay
from safecli.algorithms import get_algorithm
from tests.tiny_runs import tiny_trainer, trained_with_rollouts


def _filled(n_added, capacity=7, seed=0):
    rng = np.random.default_rng(seed)
    rep = StackedReplay(2, capacity, 1, 3, store_mask=True, store_done=True)
    log = []  # per time step: (reward[2], safe[2], terminal[2], done[2], next_obs[2])
    for t in range(n_added):
        r = rng.normal(size=2).astype(np.float32)
        term = rng.random(2) < 0.2
        done = term | (rng.random(2) < 0.15)  # some time-limit cuts too
        safe = (term & (rng.random(2) < 0.5)).astype(np.float32)
        nxt = np.full((2, 1), 100.0 + t, dtype=np.float32)
        allowed = rng.random((2, 3)) < 0.6
        rep.add(np.full((2, 1), float(t)), np.zeros(2), r, safe, term, nxt, allowed, done=done)
        log.append((r, safe, term.astype(np.float32), done, nxt[:, 0], allowed))
    return rep, log


def _reference(log, t, seed, n, gamma, key):
    g, disc, last = 0.0, 1.0, t
    for k in range(n):
        j = t + k
        if j >= len(log) or (k and log[j - 1][3][seed]):
            break
        r, safe, term = log[j][0][seed], log[j][1][seed], log[j][2][seed]
        g += disc * {"rewards": r, "costs": term - safe}[key]
        disc *= gamma
        last = j
    return g, disc, log[last][2][seed], log[last][4][seed], log[last][5][seed]


@pytest.mark.parametrize("n_added", [5, 7, 12])  # part-filled, just full, wrapped around
@pytest.mark.parametrize("n", [2, 3, 5])
def test_n_step_view_equals_a_walk_over_the_episodes(n_added, n):
    rep, log = _filled(n_added)
    gamma = 0.9
    oldest = max(0, n_added - rep.capacity)
    times = np.arange(oldest, n_added)
    idx = torch.from_numpy(np.stack([times % rep.capacity, (times[::-1]) % rep.capacity]))
    batch = rep.gather(idx)
    view, disc = n_step_view(rep, batch, ("rewards", "costs"), gamma, n)
    for s in range(2):
        for b, t in enumerate(times if s == 0 else times[::-1]):
            for key in ("rewards", "costs"):
                g, d, term, nxt, allowed = _reference(log, int(t), s, n, gamma, key)
                assert view[key][s, b].item() == pytest.approx(g, rel=1e-5, abs=1e-6)
            assert disc[s, b].item() == pytest.approx(d)
            assert view["terminals"][s, b].item() == term
            assert view["next_obs"][s, b, 0].item() == nxt
            assert np.array_equal(view["next_allowed"][s, b].numpy(), allowed)
    assert torch.equal(view["obs"], batch["obs"]) and torch.equal(view["actions"], batch["actions"])


def test_n_one_is_the_batch_untouched():
    rep, _ = _filled(6)
    batch = rep.gather(torch.tensor([[0, 3], [5, 1]]))
    view, gamma = n_step_view(rep, batch, ("rewards",), 0.9, 1)
    assert view is batch and gamma == 0.9


def _train(algo, seeds, tiny_config, theta=None, env="navigation", algo_knobs=None, **train_knobs):
    """A tiny run of ``algo`` (P_safe with 3-step targets unless ``algo_knobs`` say else)."""
    train = {"train_steps": 250, "checkpoint_every": 125, "learning_starts": 50, **train_knobs}
    knobs = {"stage1_steps": 150, "safety_n_step": 3, **(algo_knobs or {})}
    trainer = tiny_trainer(tiny_config, env, algo, seeds, theta, train=train, knobs=knobs)
    return trained_with_rollouts(trainer)


@pytest.mark.parametrize("algo,theta", [("dqn", None), ("two-dqn", 0.9), ("joint-dqn", 0.9)])
def test_seed_batching_exact_with_n_step(algo, theta, tiny_config):
    batched, blog = _train(algo, [3, 7], tiny_config, theta, n_step=3)
    alone, alog = _train(algo, [7], tiny_config, theta, n_step=3)
    assert torch.equal(batched.q.online.flat[1], alone.q.online.flat[0])
    if algo != "dqn":
        assert torch.equal(batched.p.online.flat[1], alone.p.online.flat[0])
    assert [c[1] for c in blog] == [c[0] for c in alog]


def test_n_step_changes_learning_and_one_keeps_it(tiny_config):
    base, _ = _train("dqn", [3], tiny_config)
    one, _ = _train("dqn", [3], tiny_config, n_step=1)
    three, _ = _train("dqn", [3], tiny_config, n_step=3)
    assert base.replay.dones is None  # n = 1 stores nothing new
    assert torch.equal(base.q.online.flat, one.q.online.flat)
    assert not torch.equal(base.q.online.flat, three.q.online.flat)


def test_per_seed_n_gives_each_seed_its_own_view():
    rep, _ = _filled(12)
    idx = torch.tensor([[0, 3, 5, 6], [6, 1, 2, 4]])
    batch = rep.gather(idx)
    mixed, disc = n_step_view(rep, batch, ("rewards", "costs"), 0.9, np.array([1, 3]))
    three, disc3 = n_step_view(rep, batch, ("rewards", "costs"), 0.9, 3)
    for key in ("rewards", "terminals", "next_obs", "next_allowed"):
        assert torch.equal(mixed[key][0], batch[key][0]), key  # seed 0: one step
        assert torch.equal(mixed[key][1], three[key][1]), key  # seed 1: three steps
    assert torch.equal(disc[0], torch.full((4,), 0.9)) and torch.equal(disc[1], disc3[1])
    same, gamma = n_step_view(rep, batch, ("rewards",), 0.9, np.array([1, 1]))
    assert same is batch and gamma == 0.9  # one n for every seed: the scalar path


def _gated(algo, seeds, tiny_config, after):
    """Sub Hunt at θ = 0.9: 3-step P_safe from the ``after``-th goal on (None: one-step)."""
    knobs = {
        "safety_n_step": 3 if after is not None else 1,
        "safety_n_step_after_goals": after or 0,
    }
    return _train(algo, seeds, tiny_config, 0.9, env="subhunt", algo_knobs=knobs)[0]


@pytest.mark.parametrize("algo", ["joint-dqn", "two-dqn"])
def test_n_step_after_goals_is_per_seed_and_exact(algo, tiny_config):
    """Seeds 3, 7, 11 reach Sub Hunt's goal a different number of times in this budget, so
    the gate opens for some and not others: each seed still learns exactly as alone, and
    a seed that never reached the goal learns exactly as with one-step targets."""
    batched = _gated(algo, [3, 7, 11], tiny_config, after=1)
    goals = batched.goals_reached
    assert (goals >= 1).any() and (goals < 1).any()  # the gate is mixed in this batch
    for i, seed in enumerate([3, 7, 11]):
        alone = _gated(algo, [seed], tiny_config, after=1)
        assert alone.goals_reached[0] == goals[i]
        assert torch.equal(batched.p.online.flat[i], alone.p.online.flat[0])
    closed = int(np.flatnonzero(goals < 1)[0])
    one_step = _gated(algo, [[3, 7, 11][closed]], tiny_config, after=None)
    assert torch.equal(batched.p.online.flat[closed], one_step.p.online.flat[0])
    opened = int(np.flatnonzero(goals >= 1)[0])  # its n-step targets did change learning
    opened_one_step = _gated(algo, [[3, 7, 11][opened]], tiny_config, after=None)
    assert not torch.equal(batched.p.online.flat[opened], opened_one_step.p.online.flat[0])


def test_goal_count_survives_a_checkpoint(tiny_config):
    done = _gated("joint-dqn", [3, 7, 11], tiny_config, after=1)
    fresh = get_algorithm("joint-dqn").trainer_cls(
        done.domain, done.hp, done.algo, done.theta, done.seeds
    )
    fresh.load_state_dict(done.state_dict())
    assert np.array_equal(fresh.goals_reached, done.goals_reached)
