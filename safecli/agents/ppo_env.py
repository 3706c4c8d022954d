"""The training environment of one PPO seed: a gymnasium env over one simulator row that
draws from the seed's own environment generator and logs episodes as the DQN loop does.

`SeedBatchTrainer` logs a start that is already terminal as a ``started_terminal``
episode and draws again; its episode returns are discounted by the domain's γ and its
learner sees the reward times ``reward_scale``. `TrainingEnv` does the same for one row,
so a PPO run's training rows (`EpisodeLog.summary`) mean what DQN's mean. `MaskLog` sits
outside `safecli.agents.mask_wrapper.PSafeMaskWrapper` and counts, at every acting step, the
actions the mask removed and whether it fell back — the loop's mask statistics.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from safecli.agents.loop import EpisodeLog
from safecli.core.masking import allowed_actions, fallback_fired
from safecli.core.seeding import restore_rng_states, rng_states, training_generators
from safecli.domains.base import STARTED_TERMINAL, DomainSpec, RowRNG


class TrainingEnv(gym.Env):
    """One training row of ``domain`` for run seed ``seed`` (`reset`'s seed is ignored:
    episodes follow the seed's environment generator, as in the DQN loop)."""

    def __init__(self, domain: DomainSpec, options: dict, seed: int, gamma: float, scale: float):
        self.sim = domain.make_sim(1, **options)
        self.gen = training_generators(seed).env
        self.rng = RowRNG([self.gen], 1)
        self.gamma, self.reward_scale = gamma, scale
        self.action_space = gym.spaces.Discrete(self.sim.n_actions)
        self.observation_space = gym.spaces.Box(
            low=np.float32(self.sim.obs_low),
            high=np.float32(self.sim.obs_high),
            shape=(self.sim.obs_dim,),
            dtype=np.float32,
        )
        self.log = EpisodeLog()
        self.ep_return, self.ep_discount, self.ep_length = 0.0, 1.0, 0

    def _obs(self) -> np.ndarray:
        return self.sim.observe()[0].astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        while bool(self.sim.reset(self.rng)[0]):
            self.log.outcomes.append(STARTED_TERMINAL)
            self.log.returns.append(0.0)
            self.log.lengths.append(0)
        self.sim.state["start_terminal"][:] = False
        self.ep_return, self.ep_discount, self.ep_length = 0.0, 1.0, 0
        return self._obs(), {}

    def step(self, action):
        result = self.sim.step(np.array([int(action)]), self.rng)
        reward = float(result.reward[0])
        self.ep_return += self.ep_discount * reward
        self.ep_discount *= self.gamma
        self.ep_length += 1
        if bool(result.done[0]):
            self.log.outcomes.append(int(result.outcome[0]))
            self.log.returns.append(self.ep_return)
            self.log.lengths.append(self.ep_length)
        obs = self._obs()
        terminated, truncated = bool(result.terminated[0]), bool(result.truncated[0])
        return obs, reward * self.reward_scale, terminated, truncated, {}

    def take_log(self) -> EpisodeLog:
        """The episodes since the last call (a checkpoint's rollout)."""
        log, self.log = self.log, EpisodeLog()
        return log

    # ---- resumable state -----------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "sim": {
                k: torch.from_numpy(np.ascontiguousarray(v))
                for k, v in self.sim.get_state().items()
            },
            "rng": rng_states([self.gen]),
            "episode": [self.ep_return, self.ep_discount, self.ep_length],
            "log": self.log.state(),
        }

    def load_state(self, sd: dict[str, Any]) -> None:
        self.sim.set_state({k: v.numpy() for k, v in sd["sim"].items()})
        restore_rng_states([self.gen], sd["rng"])
        ret, disc, length = sd["episode"]
        self.ep_return, self.ep_discount, self.ep_length = float(ret), float(disc), int(length)
        self.log = EpisodeLog.from_state(sd["log"])


class AllActions(gym.Wrapper):
    """Every action allowed: MaskablePPO on it is PPO (the unmasked baseline)."""

    def action_masks(self) -> np.ndarray:
        return np.ones(self.action_space.n, dtype=bool)


class MaskLog(gym.Wrapper):
    """The mask of the `PSafeMaskWrapper` inside, with the loop's mask statistics."""

    def __init__(self, env: gym.Wrapper):
        super().__init__(env)
        self._acting: tuple[np.ndarray, bool] | None = None

    def action_masks(self) -> np.ndarray:
        p = self.env.p_safe()
        allowed = allowed_actions(p, self.env.theta)
        self._acting = (allowed, bool(fallback_fired(p, self.env.theta)))
        return allowed

    def step(self, action):
        if self._acting is not None:  # MaskablePPO asked for the mask of this state
            allowed, fallback = self._acting
            log = self.env.unwrapped.log
            log.mask_steps += 1
            log.mask_removed += int(len(allowed) - allowed.sum())
            log.mask_fallbacks += int(fallback)
            self._acting = None
        return self.env.step(action)
