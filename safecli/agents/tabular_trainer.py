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
from safecli.agents.tabular import TabularSafetyQ
from safecli.config import AlgoSettings, TrainSettings
from safecli.domains.base import GOAL, DomainSpec, RowRNG
from safecli.domains.subhunt import SubHuntSim, kill_index, n_states, state_index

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
        self.sims = [SubHuntSim(self.n_envs, None) for _ in self.seeds]
        gens = [np.random.SeedSequence(s).spawn(2) for s in self.seeds]
        self.env_gens = [np.random.default_rng(g[0]) for g in gens]
        self.act_gens = [np.random.default_rng(g[1]) for g in gens]
        self.returns = [np.zeros(self.n_envs) for _ in self.seeds]
        self.lengths = [np.zeros(self.n_envs, dtype=np.int64) for _ in self.seeds]
        self.logs = [EpisodeLog() for _ in self.seeds]
        self.global_step = 0
        self._started = False

    def stages(self) -> list[Stage]:
        return [Stage(1, self.hp.train_steps, 0.0, 0.0)]

    @property
    def total_steps(self) -> int:
        return self.hp.train_steps

    def _rng(self, i: int) -> RowRNG:
        return RowRNG(self.env_gens[i], self.n_envs)

    def train(self, on_checkpoint) -> None:
        if not self._started:
            for i, sim in enumerate(self.sims):
                sim.reset(self._rng(i))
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
        sim, agent = self.sims[i], self.agents[i]
        s = state_index(sim.state)
        discount = self.gamma ** sim.state["t"]
        a = agent.act(s, self.act_gens[i])
        result = sim.step(a, self._rng(i))
        killed = result.outcome == GOAL
        agent.update(s, a, state_index(sim.state), killed.astype(np.float64), result.terminated)
        self.returns[i] += discount * result.reward
        self.lengths[i] += 1
        done = np.flatnonzero(result.done)
        log = self.logs[i]
        for r in done:
            log.outcomes.append(int(result.outcome[r]))
            log.returns.append(float(self.returns[i][r]))
            log.lengths.append(int(self.lengths[i][r]))
        self.returns[i][done] = 0.0
        self.lengths[i][done] = 0
        if len(done):
            sim.reset(self._rng(i), done)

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
        return {
            "seeds": list(self.seeds),
            "global_step": self.global_step,
            "agents": [
                {k: torch.from_numpy(np.asarray(v)) for k, v in a.state_dict().items()}
                for a in self.agents
            ],
            "sims": [{k: torch.from_numpy(v) for k, v in s.get_state().items()} for s in self.sims],
            "env_rngs": [g.bit_generator.state for g in self.env_gens],
            "act_rngs": [g.bit_generator.state for g in self.act_gens],
            "returns": [torch.from_numpy(r.copy()) for r in self.returns],
            "lengths": [torch.from_numpy(x.copy()) for x in self.lengths],
            "logs": [log.state() for log in self.logs],
        }

    def load_state_dict(self, sd: dict) -> None:
        if list(sd["seeds"]) != self.seeds:
            raise ValueError("checkpoint belongs to other seeds")
        self.global_step = int(sd["global_step"])
        for agent, st in zip(self.agents, sd["agents"], strict=True):
            agent.load_state_dict({k: v.numpy() for k, v in st.items()})
        for sim, st in zip(self.sims, sd["sims"], strict=True):
            sim.set_state({k: v.numpy() for k, v in st.items()})
        for g, st in zip(self.env_gens, sd["env_rngs"], strict=True):
            g.bit_generator.state = st
        for g, st in zip(self.act_gens, sd["act_rngs"], strict=True):
            g.bit_generator.state = st
        self.returns = [r.numpy().copy() for r in sd["returns"]]
        self.lengths = [x.numpy().copy() for x in sd["lengths"]]
        self.logs = [EpisodeLog.from_state(x) for x in sd["logs"]]
        self._started = True
