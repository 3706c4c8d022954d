"""One gymnasium ``Env`` over any batched simulator (a batch of one row).

The single-row simulator draws from ``self.np_random`` in per-row mode, so an episode from
``reset(seed=s)`` is exactly row 0 of a batched simulator whose generator is
``numpy.random.default_rng(s)``. ``gym.make`` leaves ``max_steps`` at None: the registered
``max_episode_steps`` (gymnasium's ``TimeLimit``) ends the episode instead.
``info["cost"]`` is 1.0 on the step that enters an unsafe state, else 0.0. The batched
counterpart is `safecli.domains.vector_env.SafeCLIVectorEnv`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from safecli.domains.base import (
    OUTCOME_NAMES,
    RUNNING,
    UNSAFE,
    BatchedSim,
    RowRNG,
    load_sim_class,
)


class SafeCLIEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        sim_cls: type[BatchedSim] | str,
        max_steps: int | None = None,
        render_mode: str | None = None,
        **options: Any,
    ):
        if isinstance(sim_cls, str):
            sim_cls = load_sim_class(sim_cls)
        self.sim = sim_cls(1, max_steps, **options)
        self.render_mode = render_mode
        self.action_space = gym.spaces.Discrete(sim_cls.n_actions)
        self.observation_space = gym.spaces.Box(
            low=np.float32(sim_cls.obs_low),
            high=np.float32(sim_cls.obs_high),
            shape=(sim_cls.obs_dim,),
            dtype=np.float32,
        )
        self._rng: RowRNG | None = None
        self._trace: list[dict[str, np.ndarray]] = []

    def _obs(self) -> np.ndarray:
        return self.sim.observe()[0].astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._rng = RowRNG([self.np_random], 1)
        started_terminal = bool(self.sim.reset(self._rng)[0])
        self._trace = [self.sim.get_state()]
        info = {"started_terminal": started_terminal, **self.sim.info(0)}
        return self._obs(), info

    def step(self, action):
        if self._rng is None:
            raise RuntimeError("call reset() before step()")
        result = self.sim.step(np.array([int(action)]), self._rng)
        self._trace.append(self.sim.get_state())
        info: dict[str, Any] = dict(self.sim.info(0))
        # Constrained-RL convention (Safety-Gymnasium, OmniSafe): a per-step cost signal.
        info["cost"] = float(result.outcome[0] == UNSAFE)
        if result.outcome[0] != RUNNING:
            info["outcome"] = OUTCOME_NAMES[int(result.outcome[0])]
        return (
            self._obs(),
            float(result.reward[0]),
            bool(result.terminated[0]),
            bool(result.truncated[0]),
            info,
        )

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.sim.render_frame(self._trace)
