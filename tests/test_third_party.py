"""Every safecli environment works unchanged with third-party gymnasium tooling.

Judges: gymnasium's own ``check_env``, ``gymnasium.vector.SyncVectorEnv``, and a short
stable-baselines3 DQN run (skipped where stable-baselines3 is not installed, and per
domain where its module does not exist yet). highway-env's intersection is left out: it
is itself a third-party environment, steps at ≈ 25 steps/s, and has its own checker test
in tests/test_highway.py.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safecli.domains  # noqa: F401  (registers the gymnasium ids)
from safecli.domains.registry import get_domain

DOMAINS = ["subhunt", "continuum", "navigation", "urban"]


def make_env(name: str) -> gym.Env:
    """``gymnasium.make`` the domain's registered id, skipping a domain not built yet."""
    spec = get_domain(name)
    pytest.importorskip(spec.sim_path.partition(":")[0])
    return gym.make(spec.gym_id)


@pytest.mark.parametrize("name", DOMAINS)
def test_gymnasium_env_checker_accepts_the_env(name):
    env = make_env(name)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("name", DOMAINS)
def test_sync_vector_env_steps_and_autoresets(name):
    make_env(name)  # skip early if the domain is missing
    gym_id = get_domain(name).gym_id
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(gym_id) for _ in range(3)])
    obs, _ = envs.reset(seed=0)
    envs.action_space.seed(0)
    assert obs.shape == (3, *envs.single_observation_space.shape)
    ended = 0
    for _ in range(150):
        obs, reward, terminated, truncated, _ = envs.step(envs.action_space.sample())
        assert obs.dtype == np.float32 and reward.shape == (3,)
        ended += int((terminated | truncated).sum())
    assert ended > 0  # every domain ends some episode within 150 random steps
    envs.close()


@pytest.mark.parametrize("name", DOMAINS)
def test_stable_baselines3_dqn_trains_and_predicts(name):
    sb3 = pytest.importorskip("stable_baselines3")
    env = make_env(name)
    model = sb3.DQN(
        "MlpPolicy",
        env,
        learning_starts=100,
        buffer_size=1_000,
        batch_size=32,
        train_freq=8,  # few gradient steps: this checks the interface, not learning
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
