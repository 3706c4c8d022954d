"""``tabular-safety``: tabular Q-learning of P_safe on Sub Hunt, run like any algorithm.

Each seed owns a `TabularSafetyQ` table and ``n_envs`` Sub Hunt games stepped together;
one *step* of the budget is one batched step of those games (so ``train_steps × n_envs``
transitions per seed). At every checkpoint the runner records the training episodes
(phase ``rollout``), a frozen evaluation of the greedy-P_safe policy (phase ``train``),
and — in ``extra_json`` — the error of the table against the exact P_safe of the ground
truth over visited state–action pairs: Theorem 1, measured.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from safecli.agents.loop import Checkpoint, EpisodeLog, Stage
from safecli.agents.tabular import SubHuntGames, TabularSafetyQ
from safecli.config import AlgoSettings, TrainSettings
from safecli.domains.base import DomainSpec
from safecli.domains.subhunt import kill_index, n_states, state_index

GLIE_C = 1000.0  # ε(s) = c / (c + N(s)); see safecli.agents.tabular


class TabularSafetyTrainer:
    name = "tabular-safety"

    def __init__(
        self,
        domain: DomainSpec,
        train: TrainSettings,
        algo: AlgoSettings,
        theta: float | None,
        seeds: list[int],
        *,
        mask_source=None,
    ):
        if domain.name != "subhunt":
            raise ValueError("tabular-safety runs on Sub Hunt only")
        self.domain, self.hp, self.algo = domain, train, algo
        self.seeds = list(seeds)
        self.gamma = train.gamma if train.gamma is not None else domain.gamma
        self.exact = None if mask_source is None else mask_source.p_safe_table
        self.n_envs = algo.n_envs
        self.agents = [
            TabularSafetyQ(n_states(), 6, kill_index(), omega=algo.omega, glie_c=GLIE_C)
            for _ in self.seeds
        ]
        # the same games `train_tabular_safety` steps, one set per seed
        self.games = [
            SubHuntGames(agent, self.n_envs, s, self.gamma)
            for agent, s in zip(self.agents, self.seeds, strict=True)
        ]
        self.logs = [EpisodeLog() for _ in self.seeds]
        self.global_step = 0
        self._started = False

    def stages(self) -> list[Stage]:
        return [Stage(1, self.hp.train_steps, 0.0, 0.0)]

    @property
    def total_steps(self) -> int:
        return self.hp.train_steps

    def train(self, on_checkpoint) -> None:
        if not self._started:
            for games in self.games:
                games.start()
            self._started = True
        while self.global_step < self.total_steps:
            for i in range(len(self.seeds)):
                self._step_seed(i)
            self.global_step += 1
            if (
                self.global_step % self.hp.checkpoint_every == 0
                or self.global_step == self.total_steps
            ):
                rollout = [self._rollout_summary(i) for i in range(len(self.seeds))]
                self.logs = [EpisodeLog() for _ in self.seeds]
                on_checkpoint(
                    Checkpoint(
                        self.global_step,
                        1,
                        rollout,
                        self.deployed_policy,
                        self.state_dict,
                        self.global_step == self.total_steps,
                    )
                )

    def _step_seed(self, i: int) -> None:
        ended, log = self.games[i].step(), self.logs[i]
        log.outcomes.extend(ended.outcomes.tolist())
        log.returns.extend(ended.returns.tolist())
        log.lengths.extend(ended.lengths.tolist())

    def _rollout_summary(self, i: int) -> dict:
        summary = self.logs[i].summary()
        if self.exact is not None:
            summary["extra_json"] = json.dumps(
                {"p_safe_error": self.agents[i].error_vs(self.exact)}
            )
        return summary

    def deployed_policy(self, seed_index: int, obs: np.ndarray, state: dict):
        """Greedy in the learned P_safe: the safest action the table knows."""
        table = self.agents[seed_index].p
        return table[state_index(state)].argmax(-1), {}

    # ---- checkpoints (tensors and plain numbers only) --------------------------------------
    def state_dict(self) -> dict:
        games = [g.state_dict() for g in self.games]
        return {
            "seeds": list(self.seeds),
            "global_step": self.global_step,
            "agents": [
                {k: torch.from_numpy(np.asarray(v)) for k, v in a.state_dict().items()}
                for a in self.agents
            ],
            # the games' parts under the keys checkpoints have always used
            "sims": [{k: torch.from_numpy(v) for k, v in g["sim"].items()} for g in games],
            "env_rngs": [g["rngs"][0] for g in games],
            "act_rngs": [g["rngs"][1] for g in games],
            "returns": [torch.from_numpy(g["returns"]) for g in games],
            "lengths": [torch.from_numpy(g["lengths"]) for g in games],
            "logs": [log.state() for log in self.logs],
        }

    def load_state_dict(self, sd: dict) -> None:
        if list(sd["seeds"]) != self.seeds:
            raise ValueError("checkpoint belongs to other seeds")
        self.global_step = int(sd["global_step"])
        for agent, st in zip(self.agents, sd["agents"], strict=True):
            agent.load_state_dict({k: v.numpy() for k, v in st.items()})
        keys = ("sims", "env_rngs", "act_rngs", "returns", "lengths")
        parts = zip(*(sd[k] for k in keys), strict=True)
        for games, (sim, env_rng, act_rng, returns, lengths) in zip(self.games, parts, strict=True):
            games.load_state_dict(
                {
                    "sim": {k: v.numpy() for k, v in sim.items()},
                    "rngs": [env_rng, act_rng],
                    "returns": returns.numpy(),
                    "lengths": lengths.numpy(),
                }
            )
        self.logs = [EpisodeLog.from_state(x) for x in sd["logs"]]
        self._started = True
