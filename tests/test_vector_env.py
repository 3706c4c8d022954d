"""The batched gymnasium vector env equals SyncVectorEnv over single envs, step by step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safecli.domains  # noqa: F401
from safecli.domains import get_domain
from safecli.domains.vector_env import SafeCLIVectorEnv


@pytest.mark.parametrize("name", ["subhunt", "continuum", "navigation", "urban"])
def test_matches_sync_vector_env_through_autoresets(name):
    gym_id = get_domain(name).gym_id
    fast = gym.make_vec(gym_id, num_envs=3, vectorization_mode="vector_entry_point")
    slow = gym.make_vec(gym_id, num_envs=3, vectorization_mode="sync")
    assert isinstance(fast, SafeCLIVectorEnv)
    assert fast.single_observation_space == slow.single_observation_space
    obs_f, _ = fast.reset(seed=11)
    obs_s, _ = slow.reset(seed=11)
    np.testing.assert_array_equal(obs_f, obs_s)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(80):
        a = rng.integers(0, fast.single_action_space.n, 3)
        f, s = fast.step(a), slow.step(a)
        for x, y in zip(f[:4], s[:4], strict=True):
            np.testing.assert_allclose(x, y)
        np.testing.assert_array_equal(f[4]["cost"], s[4]["cost"])
        ends += int((f[2] | f[3]).sum())
    assert ends > 0  # autoreset was exercised


def test_rows_are_seeded_one_by_one():
    """Row i's trajectory is that of a single env reset with seed s + i (or seed[i])."""
    vec = gym.make_vec("safecli/ContinuumWorld-v0", num_envs=4)
    single = gym.make("safecli/ContinuumWorld-v0")
    obs, _ = vec.reset(seed=[5, 9, 9, 2])
    for i, s in enumerate([5, 9, 9, 2]):
        np.testing.assert_array_equal(obs[i], single.reset(seed=s)[0])
    obs, _ = vec.reset(seed=100)
    np.testing.assert_array_equal(obs[2], single.reset(seed=102)[0])
    assert not np.array_equal(obs[0], obs[1])


def test_cost_is_one_exactly_on_unsafe_outcomes():
    env = gym.make("safecli/SubHunt-v0")
    rng = np.random.default_rng(1)
    seen = {}
    for ep in range(60):
        env.reset(seed=ep)
        while True:
            _, _, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
            expected = 1.0 if info.get("outcome") == "unsafe" else 0.0
            assert info["cost"] == expected
            if term or trunc:
                seen[info["outcome"]] = seen.get(info["outcome"], 0) + 1
                break
    assert seen.get("unsafe", 0) > 0 and seen.get("goal", 0) + seen.get("timeout", 0) > 0


def test_module_prefix_form_registers():
    env = gym.make("safecli.domains:safecli/SubHunt-v0")
    assert env.observation_space.shape == (get_domain("subhunt").sim_cls.obs_dim,)
