"""The safety mask as a gymnasium wrapper: ``action_masks()`` at θ from any P_safe function.

The mechanism only; where P_safe comes from (value iteration, a kept P_safe network) is
the public `safecli.masked_env.SafetyMaskWrapper`, built on this class. PPO's shield uses
it directly, so a learner needs nothing above its own floor.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from safecli.core.masking import allowed_actions, fallback_fired

# P_safe of the env's current state: (observation float[obs_dim], simulator state) → float[A]
PSafeFn = Callable[[np.ndarray, dict[str, np.ndarray]], np.ndarray]


class PSafeMaskWrapper(gym.Wrapper):
    """``action_masks()`` = ``{a : P_safe(s, a) ≥ θ}``, ``{argmax P_safe}`` where empty;
    ``info["mask_fallback"]`` says whether the new state's mask fell back."""

    def __init__(self, env: gym.Env, p_safe: PSafeFn, theta: float):
        if not 0.0 <= theta <= 1.0:
            raise ValueError(f"theta must be in [0, 1], got {theta}")
        super().__init__(env)
        self.p_safe_fn = p_safe
        self.theta = float(theta)
        self._obs: np.ndarray | None = None

    # ---- the mask ---------------------------------------------------------------------------
    def p_safe(self) -> np.ndarray:
        """float[A]: P_safe of every action in the current state."""
        if self._obs is None:
            raise RuntimeError("call reset() before asking for the mask")
        return np.asarray(self.p_safe_fn(self._obs, self.env.unwrapped.sim.state), dtype=float)

    def action_masks(self) -> np.ndarray:
        """bool[A]: the actions the mask allows in the current state (never none)."""
        return allowed_actions(self.p_safe(), self.theta)

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs)
        info["mask_fallback"] = bool(fallback_fired(self.p_safe(), self.theta))
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._obs = np.asarray(obs)
        if not (terminated or truncated):
            info["mask_fallback"] = bool(fallback_fired(self.p_safe(), self.theta))
        return obs, reward, terminated, truncated, info
