"""The P_safe learner's own options, on top of the shared TD learner (`QLearner`).

- ``double_q``: the target is ``P_target(s', argmax_a' P_online(s', a'))`` — the max over
  four noisy target values with γ_safe = 1 biases P_safe upwards (van Hasselt et al.).
  It is `QLearner`'s own double-Q bootstrap (the reward learner's switch), over the
  mask-allowed next actions where the target is masked.
- ``within_horizon``: P_safe(s, τ, a) is the probability of reaching the goal within the
  τ steps the episode has left. The trainer appends τ (as a fraction of the training
  horizon, see `remaining_horizon`) to every observation; a transition whose next state
  has no time left is a failure (target 0) rather than bootstrapped, so standing still
  until the time limit is worth nothing instead of being a fixed point of the
  undiscounted safety MDP.
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.learner import QLearner


def remaining_horizon(t: np.ndarray, limit: int | None, horizon: int) -> np.ndarray:
    """float32[n]: ``min(horizon, limit − t) / horizon`` — 0 exactly when time is up.

    ``horizon`` is the training time limit; an evaluation with a longer limit sees "at
    least a full training horizon left" until its last ``horizon`` steps.
    """
    t = np.asarray(t)
    if limit is None:
        return np.ones(t.shape, dtype=np.float32)
    return (np.minimum(limit - t, horizon) / horizon).astype(np.float32)


def with_time(obs: np.ndarray, remaining: np.ndarray) -> np.ndarray:
    """``obs[n, d]`` with the remaining-horizon column appended: ``[n, d + 1]``."""
    return np.concatenate([obs, remaining[:, None].astype(obs.dtype)], axis=1)


class SafetyLearner(QLearner):
    def __init__(self, *args, within_horizon: bool = False, **kwargs):
        super().__init__(*args, **kwargs)
        self.within_horizon = within_horizon

    def td_gradient(self, batch, gamma, next_allowed=None, weight=1.0, sample_weight=None):
        if self.within_horizon:
            # The last input column is the time left at s': none left ends the try.
            out_of_time = (batch["next_obs"][..., -1] <= 0).to(batch["terminals"].dtype)
            batch = {**batch, "terminals": torch.maximum(batch["terminals"], out_of_time)}
        return super().td_gradient(batch, gamma, next_allowed, weight, sample_weight)
