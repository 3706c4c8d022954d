"""A gymnasium ``VectorEnv`` over one batched simulator: N rows stepped by one numpy call.

``gymnasium.make_vec("safecli/ContinuumWorld-v0", num_envs=8)`` builds this (it is the
registered ``vector_entry_point``), so an outside agent gets the batched simulator's speed
instead of N Python environments behind ``SyncVectorEnv``.

It behaves like ``SyncVectorEnv`` over `SafeCLIEnv` in every observable way:

- seeding: ``reset(seed=s)`` seeds row ``i`` with ``s + i`` (a list seeds row by row), and
  row ``i`` then draws from its own generator only, so its trajectory is exactly that of
  ``gym.make(id).reset(seed=s + i)`` under the same actions, whatever the other rows do;
- autoreset: gymnasium's default ``NEXT_STEP`` mode — the step after an episode ends
  resets that row and returns its first observation with reward 0 and both flags False;
- ``info["cost"]``: float[N], 1.0 where the step ended in an unsafe state (with the
  vector-info mask ``info["_cost"]``), as constrained-RL libraries expect.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from safecli.core.seeding import restore_rng_states, rng_states
from safecli.domains.base import UNSAFE, BatchedSim, RowRNG, load_sim_class


class SafeCLIVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        sim_cls: type[BatchedSim] | str,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **options: Any,
    ):
        # make_vec passes the spec's max_episode_steps; the simulator truncates its rows.
        if render_mode is not None:
            raise ValueError("the batched vector env does not render; use gym.make for that")
        if isinstance(sim_cls, str):
            sim_cls = load_sim_class(sim_cls)
        self.num_envs = int(num_envs)
        self.sim = sim_cls(self.num_envs, max_episode_steps, **options)
        self.render_mode = None
        self.single_action_space = gym.spaces.Discrete(sim_cls.n_actions)
        self.single_observation_space = gym.spaces.Box(
            low=np.float32(sim_cls.obs_low),
            high=np.float32(sim_cls.obs_high),
            shape=(sim_cls.obs_dim,),
            dtype=np.float32,
        )
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rng: RowRNG | None = None
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        if seed is None or isinstance(seed, int | np.integer):
            return [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        if len(seed) != self.num_envs:
            raise ValueError(f"need {self.num_envs} seeds, got {len(seed)}")
        return list(seed)

    def reset(self, *, seed=None, options: dict | None = None):
        super().reset(seed=seed if isinstance(seed, int | np.integer) else None)
        # The same generator `gym.Env.reset(seed=s)` makes, one per row.
        rows = [gym.utils.seeding.np_random(s)[0] for s in self._seeds(seed)]
        self._rng = RowRNG(rows, self.num_envs)
        started = self.sim.reset(self._rng)
        self._needs_reset[:] = False
        info = {"started_terminal": started, "_started_terminal": np.ones_like(started)}
        return self._obs(), info

    def _obs(self) -> np.ndarray:
        return self.sim.observe().astype(np.float32)

    def step(self, actions):
        if self._rng is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        restart = np.flatnonzero(self._needs_reset)
        if len(restart):
            # Rows whose episode ended last step start over instead of stepping. The
            # simulator steps all rows at once, so their fresh state and their generators
            # are put back afterwards: each row draws exactly what a single env would.
            self.sim.reset(self._rng, restart)
            fresh = {k: v[restart].copy() for k, v in self.sim.state.items()}
            gens = [self._rng.per_row[i] for i in restart]
            saved = rng_states(gens)
        result = self.sim.step(actions, self._rng)
        reward = result.reward.copy()
        terminated, truncated = result.terminated.copy(), result.truncated.copy()
        cost = (result.outcome == UNSAFE).astype(np.float64)
        if len(restart):
            for k, v in fresh.items():
                self.sim.state[k][restart] = v
            restore_rng_states(gens, saved)
            reward[restart], cost[restart] = 0.0, 0.0
            terminated[restart], truncated[restart] = False, False
        self._needs_reset = terminated | truncated
        info = {"cost": cost, "_cost": np.ones(self.num_envs, dtype=bool)}
        return self._obs(), reward, terminated, truncated, info
