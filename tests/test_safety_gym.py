"""SafetyGymnasiumEnv: Safety-Gymnasium's six-value step, cost 1 exactly on unsafe outcomes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from safecli.domains.registry import DOMAINS
from safecli.safety_gym import make


@pytest.mark.parametrize("name", ["subhunt", "continuum", "navigation", "urban"])
def test_step_returns_the_cost_as_its_own_value(name):
    gym_id = DOMAINS[name].gym_id
    safe, plain = make(gym_id), gym.make(gym_id)
    rng = np.random.default_rng(3)
    for episode in range(4):
        obs, _ = safe.reset(seed=episode)
        np.testing.assert_array_equal(obs, plain.reset(seed=episode)[0])
        while True:
            action = int(rng.integers(safe.action_space.n))
            obs, reward, cost, terminated, truncated, info = safe.step(action)
            p_obs, p_reward, p_terminated, p_truncated, _ = plain.step(action)
            np.testing.assert_array_equal(obs, p_obs)
            assert (reward, terminated, truncated) == (p_reward, p_terminated, p_truncated)
            assert cost == (1.0 if info.get("outcome") == "unsafe" else 0.0)
            if terminated or truncated:
                break


def test_an_unsafe_episode_costs_one():
    env = make("safecli/SubHunt-v0")
    rng = np.random.default_rng(1)
    totals = {}
    for episode in range(60):
        env.reset(seed=episode)
        total = 0.0
        while True:
            *_, cost, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
            total += cost
            if terminated or truncated:
                break
        totals.setdefault(info.get("outcome"), set()).add(total)
    assert totals["unsafe"] == {1.0}
    assert all(t == {0.0} for outcome, t in totals.items() if outcome != "unsafe")
