"""highway-env's ``intersection-v0`` behind the `BatchedSim` contract (third-party, slow).

Each row is one highway-env environment (a Python list; highway-env steps one scene at a
time, so this domain is slow by nature, ≈ 20–25 steps/s per core). The learner sees the
Kinematics observation (15 vehicles × 7 features, already normalised to [−1, 1] by
highway-env) flattened to float32[105], and picks one of highway-env's discrete
meta-actions (SLOWER, IDLE, FASTER).

Mapping onto the contract (choices where the spec is silent):

- Outcomes: the ego vehicle crashed → UNSAFE; highway-env ended the episode without a
  crash (the ego car arrived at its exit) → GOAL. Rewards are highway-env's own
  (collision −5, speed bonus up to +1, arrival +1), unchanged.
- Time limit: this class owns it. ``max_steps=None`` (the registry's entry) means
  highway-env's default duration, 13 policy steps; highway-env's own duration is set one
  step longer than ``max_steps`` so that its truncation never fires first, and the base
  class reports TIMEOUT as for every other domain.
- Seeding: at reset each row draws one integer from its own `RowRNG` generator and passes
  it to ``env.reset(seed=…)``; highway-env is deterministic given that seed and the
  actions, so the seeding contract holds.
- Checkpoints: a highway-env scene cannot be copied into arrays, so ``self.state`` keeps
  the episode's seed and its actions so far. `set_state` rebuilds every in-progress
  episode by resetting its environment with that seed and replaying those actions
  (exact, as highway-env is deterministic; costs up to ``max_steps`` steps per row).
  `take` moves the parent's environment objects into the new simulator instead, so the
  parent must not be stepped afterwards.
- Rows whose episode is over (terminal, or at the time limit) are not stepped again until
  they are reset; they return reward 0 and RUNNING.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np

from safecli.domains.base import GOAL, RUNNING, UNSAFE, BatchedSim, RowRNG

ENV_ID = "intersection-v0"
DEFAULT_DURATION = 13  # highway-env's intersection duration: 13 s at 1 policy step per s
VEHICLES, FEATURES = 15, 7  # highway-env's default Kinematics observation for this scene
SEED_HIGH = 2**31 - 1


def make_highway_env(duration: int):
    """One ``intersection-v0`` environment whose own time limit is ``duration`` steps."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the highway-env ids)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # "-v0 is out of date"
        env = gym.make(
            ENV_ID,
            render_mode="rgb_array",
            disable_env_checker=True,
            config={"duration": duration},
        )
    cfg = env.unwrapped.config
    if cfg["observation"]["vehicles_count"] != VEHICLES or cfg["policy_frequency"] != 1:
        raise RuntimeError("highway-env's intersection defaults changed; update HighwaySim")
    return env


class HighwaySim(BatchedSim):
    n_actions = 3
    obs_dim = VEHICLES * FEATURES
    action_names = ("slower", "idle", "faster")
    obs_low = -1.0
    obs_high = 1.0

    def __init__(self, n: int, max_steps: int | None = None):
        super().__init__(n, DEFAULT_DURATION if max_steps is None else max_steps)
        self._envs: list[Any] = []

    def _init_state(self) -> None:
        self.state["obs"] = np.zeros((self.n, self.obs_dim), dtype=np.float32)
        self.state["seed"] = np.zeros(self.n, dtype=np.int64)
        self.state["actions"] = np.zeros((self.n, self.max_steps), dtype=np.int8)
        self.state["over"] = np.ones(self.n, dtype=bool)  # no episode in progress

    def _env(self, row: int):
        while len(self._envs) <= row:  # created on first use: each costs ~0.1 s
            self._envs.append(make_highway_env(self.max_steps + 1))
        return self._envs[row]

    def _reset_env(self, row: int, seed: int) -> None:
        obs, _ = self._env(row).reset(seed=seed)
        self.state["obs"][row] = np.asarray(obs, dtype=np.float32).ravel()

    def _reset_rows(self, rows: np.ndarray, rng: RowRNG) -> np.ndarray:
        seeds = np.asarray(rng.integers(0, SEED_HIGH, rows), dtype=np.int64)
        for row, seed in zip(rows, seeds, strict=True):
            self._reset_env(int(row), int(seed))
        self.state["seed"][rows] = seeds
        self.state["actions"][rows] = 0
        self.state["over"][rows] = False
        return np.zeros(len(rows), dtype=bool)

    def _step_row(self, row: int, action: int) -> tuple[float, int]:
        """Step one row's environment; returns (reward, outcome) and updates its state."""
        t = int(self.state["t"][row])
        obs, reward, terminated, truncated, info = self._env(row).step(action)
        self.state["obs"][row] = np.asarray(obs, dtype=np.float32).ravel()
        self.state["actions"][row, t] = action
        if truncated and not terminated:
            raise RuntimeError("highway-env truncated before max_steps; its duration is too short")
        outcome = RUNNING
        if terminated:
            outcome = UNSAFE if info.get("crashed", False) else GOAL
            self.state["over"][row] = True
        elif t + 1 >= self.max_steps:
            self.state["over"][row] = True
        return float(reward), outcome

    def _step(self, actions: np.ndarray, rng: RowRNG) -> tuple[np.ndarray, np.ndarray]:
        reward = np.zeros(self.n)
        outcome = np.full(self.n, RUNNING, dtype=np.int8)
        for row in np.flatnonzero(~self.state["over"]):  # highway-env has no batched step
            reward[row], outcome[row] = self._step_row(int(row), int(actions[row]))
        return reward, outcome

    def observe(self) -> np.ndarray:
        return self.state["obs"].copy()

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore arrays, then rebuild each in-progress scene by replaying its actions."""
        super().set_state(state)
        for row in np.flatnonzero(~self.state["over"]):
            row = int(row)
            self._reset_env(row, int(self.state["seed"][row]))
            for k in range(int(self.state["t"][row])):
                obs, *_ = self._env(row).step(int(self.state["actions"][row, k]))
            if self.state["t"][row] > 0:
                self.state["obs"][row] = np.asarray(obs, dtype=np.float32).ravel()

    def take(self, rows: np.ndarray) -> HighwaySim:
        """A simulator of ``rows`` that takes over their environments (no replay)."""
        rows = np.asarray(rows, dtype=np.int64)
        sub = HighwaySim(len(rows), self.max_steps)
        sub.state = {k: v[rows].copy() for k, v in self.state.items()}
        sub._envs = [self._env(int(r)) for r in rows]
        return sub

    def info(self, row: int) -> dict[str, Any]:
        return {"episode_seed": int(self.state["seed"][row])}

    def render_frame(self, trace: list[dict[str, np.ndarray]]) -> np.ndarray:
        """highway-env's own top view of row 0's current scene (``trace`` is not needed)."""
        env = self._env(0)
        frame = env.render()
        env.unwrapped.enable_auto_render = False  # keep later steps free of rendering
        return np.asarray(frame, dtype=np.uint8)
