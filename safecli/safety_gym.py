"""The domains in Safety-Gymnasium's API, for constrained-RL code (PPO-Lag, CPO, …).

Safety-Gymnasium (and OmniSafe's wrappers of it) return the cost as its own value:
``step(action) → (obs, reward, cost, terminated, truncated, info)``. Here the cost is 1.0
on the step that ends in an unsafe state and 0.0 otherwise, so the episode's summed cost is
1 exactly when it failed, and a cost budget ``d`` bounds P(unsafe) by ``d``:

    env = SafetyGymnasiumEnv(gym.make("safecli/ContinuumWorld-v0"))
    obs, info = env.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())

``reset`` is gymnasium's. The cost also stays in ``info["cost"]``, where the plain
gymnasium env puts it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class SafetyGymnasiumEnv(gym.Wrapper):
    """A safecli env whose ``step`` returns the cost between reward and ``terminated``."""

    def step(self, action) -> tuple[np.ndarray, float, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(reward), float(info["cost"]), terminated, truncated, info


def make(env_id: str, **kwargs: Any) -> SafetyGymnasiumEnv:
    """``gym.make(env_id, **kwargs)`` in Safety-Gymnasium's API."""
    import safecli.domains  # noqa: F401  (registers the ids)

    return SafetyGymnasiumEnv(gym.make(env_id, **kwargs))
