"""A learned shield at deployment only: DQN trained unmasked, Two-DQN's mask at test time.

Stage 1 is Two-DQN's stage 1 exactly (the same P_safe learner, behaviour, budget and
settings: the algorithm reads Two-DQN's knobs). Stage 2 is plain, unmasked DQN, started
from the very state DQN starts from — fresh generators from the seed, every episode
restarted, an empty buffer — so its Q network is DQN's bit for bit. Only the deployed
policy keeps to ``{a : P_safe(s, a) ≥ θ}``. Set beside DQN (same Q, no mask) and Two-DQN
(same mask, masked exploration) it separates "a safer policy" from "safer exploration";
with θ = 0 its evaluation is DQN's.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from safecli.agents.exploration import draw_uniforms, epsilon_greedy
from safecli.agents.loop import ActResult, Stage
from safecli.agents.two_stage import TwoDQN
from safecli.core.seeding import training_generators
from safecli.domains.base import RowRNG


class DeployShieldDQN(TwoDQN):
    name = "deploy-shield"

    def __init__(self, domain, train, algo, theta, seeds, **kwargs):
        # The mask never enters learning here, so no masked Bellman target (and no stored
        # next-state masks) whatever Two-DQN's settings say.
        algo = dataclasses.replace(algo, mask_bellman=False)
        super().__init__(domain, train, algo, theta, seeds, **kwargs)

    def on_stage_start(self, stage: Stage) -> None:
        super().on_stage_start(stage)  # stage 2: the buffer is emptied
        if stage.number != 2:
            return
        # DQN's starting point: its generators as spawned from the seed, fresh episodes
        # (episodes running at the boundary are dropped; the checkpoint there logged all
        # finished ones). Idempotent, so a resume landing on the boundary redoes it alike.
        gens = [training_generators(s) for s in self.seeds]
        self.env_rngs = [g.env for g in gens]
        self.act_rngs = [g.act for g in gens]
        self.replay_rngs = [g.replay for g in gens]
        self.env_rng = RowRNG(self.env_rngs, self.n)
        self.ep_return[:], self.ep_discount[:], self.ep_length[:] = 0.0, 1.0, 0
        self._reset_rows(np.arange(self.n))

    def act(self, stage: Stage, step: int, obs: torch.Tensor, epsilon: float) -> ActResult:
        if stage.number == 1:
            return super().act(stage, step, obs, epsilon)
        values = self.q.values(obs)[:, 0]  # unmasked ε-greedy, exactly DQN's
        u = draw_uniforms(self.act_rngs, 2)
        return ActResult(epsilon_greedy(values, None, epsilon, u[:, 0], u[:, 1]))

    def next_allowed(self, stage: Stage, obs: torch.Tensor):
        return None
