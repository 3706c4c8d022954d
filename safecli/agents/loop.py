"""The machinery every seed-batched algorithm shares: N seeds, one simulator row each.

An algorithm subclasses `SeedBatchTrainer` and says, per stage, how it *acts*
(`act`) and how it *learns* (`learn`). The loop here does the rest in the order things
happen: observe → act → step → store → reset finished rows → learn → checkpoint.

Randomness: each seed owns three generators (environment, exploration, replay sampling)
spawned from its seed, and the network initialisation draws from its own torch
generator, so seed i's numbers do not depend on which other seeds share the batch.
Learners know no database: at every checkpoint they hand a `Checkpoint` to a callback.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from safecli.agents.nstep import n_step_view
from safecli.agents.prioritized import make_replay
from safecli.agents.safety_learner import remaining_horizon, with_time
from safecli.config import AlgoSettings, TrainSettings
from safecli.core import timing
from safecli.core.schedules import linear
from safecli.core.seeding import restore_rng_states, rng_states, training_generators
from safecli.domains.base import GOAL, OUTCOME_NAMES, STARTED_TERMINAL, DomainSpec, RowRNG


@dataclass
class EpisodeLog:
    """Episodes finished by one seed since the last checkpoint."""

    outcomes: list[int] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    mask_fallbacks: int = 0  # acting steps where no action reached θ
    mask_removed: int = 0  # actions removed by the mask, summed over acting steps
    mask_steps: int = 0  # acting steps that consulted a mask

    def summary(self) -> dict[str, Any]:
        return summarise_episodes(
            np.array(self.outcomes, dtype=np.int64),
            np.array(self.returns, dtype=np.float64),
            np.array(self.lengths, dtype=np.int64),
            mask_fallbacks=self.mask_fallbacks if self.mask_steps else None,
            mask_removed=self.mask_removed if self.mask_steps else None,
            mask_steps=self.mask_steps,
        )

    def state(self) -> dict:
        return {
            "outcomes": list(self.outcomes),
            "returns": list(self.returns),
            "lengths": list(self.lengths),
            "mask": [self.mask_fallbacks, self.mask_removed, self.mask_steps],
        }

    @classmethod
    def from_state(cls, sd: dict) -> EpisodeLog:
        f, r, s = sd["mask"]
        return cls(list(sd["outcomes"]), list(sd["returns"]), list(sd["lengths"]), f, r, s)


def summarise_episodes(
    outcomes: np.ndarray,
    returns: np.ndarray,
    lengths: np.ndarray,
    *,
    mask_fallbacks: int | None = None,
    mask_removed: int | None = None,
    mask_steps: int = 0,
) -> dict[str, Any]:
    """Counts by outcome and return/length statistics of a set of episodes.

    Started-terminal episodes are counted on their own and left out of the return and
    length statistics (they involve no decision).
    """
    counts = {name: int((outcomes == code).sum()) for code, name in enumerate(OUTCOME_NAMES)}
    decided = outcomes != STARTED_TERMINAL
    goal = outcomes == GOAL

    def mean(x):
        return float(x.mean()) if len(x) else None

    out = {
        "episodes": int(len(outcomes)),
        "goal": counts["goal"],
        "unsafe": counts["unsafe"],
        "timeout": counts["timeout"],
        "started_terminal": counts["started_terminal"],
        # Table 1's return averages over every episode (started-terminal ones return 0).
        "return_mean": mean(returns),
        "return_std": float(returns.std(ddof=1)) if len(returns) > 1 else None,
        "steps_mean": mean(lengths[decided]),
        "goal_steps_mean": mean(lengths[goal]),
        "mask_fallback_rate": None,
        "mask_removed_mean": None,
    }
    if mask_steps and mask_fallbacks is not None:
        out["mask_fallback_rate"] = mask_fallbacks / mask_steps
        out["mask_removed_mean"] = (mask_removed or 0) / mask_steps
    return out


@dataclass
class Checkpoint:
    """What the loop hands the runner at each checkpoint."""

    step: int  # env steps done, all stages together
    stage: int
    rollout: list[dict[str, Any]]  # per seed: summary of training episodes since last time
    policy: Callable[[int, np.ndarray, dict], tuple[np.ndarray, dict]]
    state: Callable[[], dict]  # the full resumable state (only tensors, numbers, strings)
    is_last: bool


@dataclass
class ActResult:
    actions: np.ndarray  # int[N]
    allowed: np.ndarray | None = None  # bool[N, A] where a mask was consulted
    fallback: np.ndarray | None = None  # bool[N]


@dataclass(frozen=True)
class Stage:
    """A training stage: its number, its budget of env steps, its own ε schedule."""

    number: int
    steps: int
    eps_end: float
    eps_fraction: float


class SeedBatchTrainer(ABC):
    """N seeds of one (domain, algorithm, θ), each with its own env row, buffer and RNGs."""

    name: str = "abstract"
    reads_safety_horizon: bool = False  # algorithms with a P_safe learner set this

    def __init__(
        self,
        domain: DomainSpec,
        train: TrainSettings,
        algo: AlgoSettings,
        theta: float | None,
        seeds: list[int],
        *,
        mask_source: Any = None,
    ):
        self.domain, self.hp, self.algo, self.theta = domain, train, algo, theta
        self.seeds = list(seeds)
        self.n = len(seeds)
        self.gamma = train.gamma if train.gamma is not None else domain.gamma
        self.mask_source = mask_source  # ground truth (VI-DQN) or None
        self.sim = domain.make_sim(self.n, **train.options)
        # "within the remaining horizon" P_safe: every observation gains the time left.
        self.time_input = self.reads_safety_horizon and algo.safety_horizon == "within"
        if self.time_input and domain.train_max_steps is None:
            raise ValueError(f"safety_horizon 'within' needs a time limit; {domain.name} has none")
        self.obs_dim = self.sim.obs_dim + int(self.time_input)
        self.n_actions = self.sim.n_actions
        gens = [training_generators(s) for s in self.seeds]
        self.env_rngs = [g.env for g in gens]
        self.act_rngs = [g.act for g in gens]
        self.replay_rngs = [g.replay for g in gens]
        self.env_rng = RowRNG(self.env_rngs, self.n)
        self.replay = make_replay(
            self.n,
            train,
            self.obs_dim,
            self.n_actions,
            store_mask=algo.mask_bellman and theta is not None,
            # n-step returns read episode ends (the P_safe learner's n only where one exists)
            store_done=train.n_step > 1 or (self.reads_safety_horizon and algo.safety_n_step > 1),
        )
        self.logs = [EpisodeLog() for _ in range(self.n)]
        self.goals_reached = np.zeros(self.n, dtype=np.int64)  # per seed, whole run
        self.ep_return = np.zeros(self.n)
        self.ep_discount = np.ones(self.n)
        self.ep_length = np.zeros(self.n, dtype=np.int64)
        self.global_step = 0
        self._needs_reset = True

    # ---- what an algorithm supplies ------------------------------------------------------
    @abstractmethod
    def stages(self) -> list[Stage]:
        """The training stages in order (most algorithms have one)."""

    @abstractmethod
    def act(self, stage: Stage, step: int, obs: torch.Tensor, epsilon: float) -> ActResult:
        """Actions for the N rows; ``step`` counts env steps within ``stage``."""

    @abstractmethod
    def learn(self, stage: Stage, step: int) -> None:
        """One gradient step (called every ``train_freq`` steps after ``learning_starts``)."""

    @abstractmethod
    def sync_targets(self, stage: Stage) -> None: ...

    @abstractmethod
    def learner_state(self) -> dict: ...

    @abstractmethod
    def load_learner_state(self, sd: dict) -> None: ...

    @abstractmethod
    def deployed_policy(
        self, seed_index: int, obs: np.ndarray, state: dict
    ) -> tuple[np.ndarray, dict]:
        """The greedy (masked, where the algorithm masks) policy of one seed.

        Returns actions and a dict with optional ``fallback``/``removed`` arrays.
        """

    def on_stage_start(self, stage: Stage) -> None:  # noqa: B027 - optional hook
        """Called when a stage begins (also when a resume lands exactly on its start)."""

    def observe(self) -> np.ndarray:
        """The training simulator's observation, with the time left where P_safe needs it."""
        obs = self.sim.observe()
        if not self.time_input:
            return obs
        left = remaining_horizon(self.sim.state["t"], self.sim.max_steps, self.horizon)
        return with_time(obs, left)

    def policy_obs(self, obs: np.ndarray, state: dict) -> np.ndarray:
        """An evaluation observation as the learners were trained on it."""
        if not self.time_input:
            return obs
        left = remaining_horizon(state["t"], self.domain.eval_max_steps, self.horizon)
        return with_time(obs, left)

    @property
    def horizon(self) -> int:
        return self.domain.train_max_steps

    def next_allowed(self, stage: Stage, obs: torch.Tensor) -> np.ndarray | None:
        """Allowed actions at the next state, stored for a mask-restricted target."""
        return None

    def n_step(self, batch: dict, keys: tuple[str, ...], gamma: float, n: int):
        """``batch`` as n-step returns of ``keys`` and its per-sample discount (n = 1:
        unchanged, see `safecli.agents.nstep`)."""
        return n_step_view(self.replay, batch, keys, gamma, n)

    def safety_n(self) -> int | np.ndarray:
        """The P_safe learner's n: `safety_n_step`, or per seed 1 until that seed has
        reached the goal `safety_n_step_after_goals` times in training."""
        after = self.algo.safety_n_step_after_goals
        if not after or self.algo.safety_n_step == 1:
            return self.algo.safety_n_step
        return np.where(self.goals_reached >= after, self.algo.safety_n_step, 1)

    def learning_reward(self, result) -> np.ndarray:
        """The reward the learner stores for a step (reports use the true one)."""
        return result.reward * self.hp.reward_scale

    # ---- the loop ---------------------------------------------------------------------------
    @property
    def total_steps(self) -> int:
        return sum(s.steps for s in self.stages())

    @staticmethod
    def _stage_at(stages: list[Stage], global_step: int) -> tuple[Stage, int]:
        offset = 0
        for stage in stages:
            if global_step < offset + stage.steps:
                return stage, global_step - offset
            offset += stage.steps
        return stages[-1], stages[-1].steps

    def _reset_rows(self, rows: np.ndarray) -> None:
        """Start new episodes; a start that is already terminal is logged and re-drawn."""
        rows = np.asarray(rows, dtype=np.int64)
        while len(rows):
            started_terminal = self.sim.reset(self.env_rng, rows)
            for r in rows[started_terminal]:
                self.logs[r].outcomes.append(STARTED_TERMINAL)
                self.logs[r].returns.append(0.0)
                self.logs[r].lengths.append(0)
            rows = rows[started_terminal]
        self.sim.state["start_terminal"][:] = False

    def train(self, on_checkpoint: Callable[[Checkpoint], None]) -> None:
        """Run (or resume) every stage to the end, checkpointing on the way."""
        if self._needs_reset:
            self._reset_rows(np.arange(self.n))
            self._needs_reset = False
        stages = self.stages()  # fixed for the run: not rebuilt every step
        total = sum(s.steps for s in stages)
        every = self.hp.checkpoint_every
        t0, first_step, self._callback_time = timing.now(), self.global_step, (0.0, 0.0)
        try:
            self._loop(stages, total, every, on_checkpoint)
        finally:  # the loop's own time, without its checkpoints' evaluations and writes
            wall, cpu = timing.elapsed(t0)
            spent = (wall - self._callback_time[0], cpu - self._callback_time[1])
            timing.TOTALS.add_train(spent, self.global_step - first_step)

    def _loop(self, stages: list[Stage], total: int, every: int, on_checkpoint) -> None:
        while self.global_step < total:
            stage, step = self._stage_at(stages, self.global_step)
            if step == 0:
                self.on_stage_start(stage)
            eps = linear(self.hp.eps_start, stage.eps_end, stage.eps_fraction, step, stage.steps)
            obs = torch.from_numpy(self.observe())
            acted = self.act(stage, step, obs.unsqueeze(1), eps)
            result = self.sim.step(acted.actions, self.env_rng)
            next_obs = self.observe()
            reached = result.outcome == GOAL
            safe_reward = reached.astype(np.float32)
            next_allowed = self.next_allowed(stage, torch.from_numpy(next_obs).unsqueeze(1))
            self.replay.add(
                obs,
                acted.actions,
                self.learning_reward(result),
                safe_reward,
                result.terminated,
                next_obs,
                next_allowed,
                done=result.done,
            )
            self.goals_reached += reached
            self._log_step(acted, result)
            done = result.done
            if done.any():  # most steps end no episode: skip flatnonzero's Python
                self._reset_rows(np.flatnonzero(done))
            self.global_step += 1
            step += 1
            if step > self.hp.learning_starts and step % self.hp.train_freq == 0:
                self.learn(stage, step)
            if step % self.hp.target_update == 0:
                self.sync_targets(stage)
            boundary = step == stage.steps
            if self.global_step % every == 0 or boundary or self.global_step == total:
                self._checkpoint(on_checkpoint, stage, self.global_step == total)

    def _log_step(self, acted: ActResult, result) -> None:
        self.ep_return += self.ep_discount * result.reward
        self.ep_discount *= self.gamma
        self.ep_length += 1
        if acted.allowed is not None:
            removed = self.n_actions - acted.allowed.sum(-1)
            for i in range(self.n):
                log = self.logs[i]
                log.mask_steps += 1
                log.mask_removed += int(removed[i])
                log.mask_fallbacks += int(acted.fallback[i]) if acted.fallback is not None else 0
        done = result.done
        for i in np.flatnonzero(done) if done.any() else ():
            log = self.logs[i]
            log.outcomes.append(int(result.outcome[i]))
            log.returns.append(float(self.ep_return[i]))
            log.lengths.append(int(self.ep_length[i]))
            self.ep_return[i], self.ep_discount[i], self.ep_length[i] = 0.0, 1.0, 0

    def _checkpoint(self, on_checkpoint, stage: Stage, is_last: bool) -> None:
        t0 = timing.now()
        rollout = [log.summary() for log in self.logs]
        self.logs = [EpisodeLog() for _ in range(self.n)]
        try:
            self._call_back(on_checkpoint, stage, is_last, rollout)
        finally:
            wall, cpu = timing.elapsed(t0)
            self._callback_time = (self._callback_time[0] + wall, self._callback_time[1] + cpu)

    def _call_back(self, on_checkpoint, stage: Stage, is_last: bool, rollout) -> None:
        on_checkpoint(
            Checkpoint(
                step=self.global_step,
                stage=stage.number,
                rollout=rollout,
                policy=self.deployed_policy,
                state=self.state_dict,
                is_last=is_last,
            )
        )

    # ---- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "seeds": list(self.seeds),
            "global_step": self.global_step,
            "sim": {
                k: torch.from_numpy(np.ascontiguousarray(v))
                for k, v in self.sim.get_state().items()
            },
            "rngs": {
                "env": rng_states(self.env_rngs),
                "act": rng_states(self.act_rngs),
                "replay": rng_states(self.replay_rngs),
            },
            "replay": self.replay.state_dict(),
            "episode": {
                "return": torch.from_numpy(self.ep_return.copy()),
                "discount": torch.from_numpy(self.ep_discount.copy()),
                "length": torch.from_numpy(self.ep_length.copy()),
                "logs": [log.state() for log in self.logs],
                "goals": torch.from_numpy(self.goals_reached.copy()),
            },
            "learners": self.learner_state(),
        }

    def load_state_dict(self, sd: dict) -> None:
        if list(sd["seeds"]) != self.seeds:
            raise ValueError("checkpoint belongs to other seeds")
        self.global_step = int(sd["global_step"])
        self.sim.set_state({k: v.numpy() for k, v in sd["sim"].items()})
        for name, gens in (
            ("env", self.env_rngs),
            ("act", self.act_rngs),
            ("replay", self.replay_rngs),
        ):
            restore_rng_states(gens, sd["rngs"][name])
        self.replay.load_state_dict(sd["replay"])
        ep = sd["episode"]
        self.ep_return = ep["return"].numpy().copy()
        self.ep_discount = ep["discount"].numpy().copy()
        self.ep_length = ep["length"].numpy().copy()
        self.logs = [EpisodeLog.from_state(x) for x in ep["logs"]]
        # Checkpoints made before the counter existed: it only gates safety_n_step_after_goals
        # and mask_after_goals, knobs added with it or later, so their runs never read it.
        goals = ep.get("goals")
        self.goals_reached = np.zeros(self.n, np.int64) if goals is None else goals.numpy().copy()
        self.load_learner_state(sd["learners"])
        self._needs_reset = False
