"""SafetyMaskWrapper: the paper's mask as ``action_masks()``, usable by MaskablePPO as is."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safecli.domains  # noqa: F401
from safecli.core.masking import allowed_actions
from safecli.masked_env import SafetyMaskWrapper


class ActionsSeen(gym.Wrapper):
    """Below the mask wrapper: the actions the agent actually sent, with the mask then."""

    def __init__(self, env):
        super().__init__(env)
        self.log: list[tuple[int, np.ndarray]] = []
        self.mask_of = None

    def step(self, action):
        self.log.append((int(action), self.mask_of()))
        return self.env.step(action)


def wrapped(p_safe, theta):
    seen = ActionsSeen(gym.make("safecli/ContinuumWorld-v0"))
    env = SafetyMaskWrapper(seen, p_safe, theta)
    seen.mask_of = env.action_masks
    return env, seen


def test_vi_mask_is_the_paper_rule(tmp_path):
    env = SafetyMaskWrapper.from_value_iteration(
        gym.make("safecli/ContinuumWorld-v0"), 0.9, tmp_path, grid=12, nodes=7
    )
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(30):
        p, mask = env.p_safe(), env.action_masks()
        np.testing.assert_array_equal(mask, allowed_actions(p, 0.9))
        assert mask.any()
        _, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(mask))))
        if term or trunc:
            env.reset()
    env.theta = 1.0  # nothing reaches 1 everywhere: the fallback keeps exactly argmax
    if not (env.p_safe() >= 1.0).any():
        assert env.action_masks().sum() == 1 and env.action_masks()[env.p_safe().argmax()]


def test_maskable_ppo_trains_with_it_unchanged():
    sb3_contrib = pytest.importorskip("sb3_contrib")
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)

    def p_safe(obs, state):  # a synthetic mask: actions 0 and 1 are never safe enough
        p = np.ones(4)
        p[:2] = 0.5
        return p

    env, seen = wrapped(p_safe, 0.9)
    model = sb3_contrib.MaskablePPO(
        "MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu"
    )
    model.learn(64)
    assert len(seen.log) >= 64
    assert all(a not in (0, 1) for a, _ in seen.log)  # the mask reached the agent
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True, action_masks=env.action_masks())
    assert int(action) in (2, 3)


def test_bad_theta_and_foreign_env():
    with pytest.raises(ValueError, match="theta"):
        SafetyMaskWrapper(gym.make("safecli/SubHunt-v0"), lambda o, s: np.ones(6), 1.5)
    with pytest.raises(ValueError, match="not a safecli environment"):
        SafetyMaskWrapper.from_value_iteration(gym.make("CartPole-v1"), 0.9)
