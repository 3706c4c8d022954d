"""Two-DQN, the two-staged masked RL of the paper (Algorithms 2 and 3).

Stage 1 learns P_safe by DQN on the safety MDP — reward 1 on reaching a goal, 0
otherwise; the paper's three techniques are switches in `AlgoSettings`: γ_safe rising
linearly from γ to 1, a larger final ε than the reward learner, a sigmoid output.
Stage 2 learns Q by DQN with a fresh replay buffer, exploring (and finally acting) only
among ``{a : P_safe(s, a) ≥ θ}`` of the frozen stage-1 network.

In the paper's terms, per seed (the loss of both stages is `learner.reference_td_gradient`'s,
written out there and tested against the hand-written gradient)::

    stage 1:  P(s,a) ← target  r_safe + γ_safe (1 − done) max_{a'} P̄(s', a')
    stage 2:  Q(s,a) ← target  r + γ (1 − done) max_{a' ∈ A(s')} Q̄(s', a'),
              A(s') every action, or A_θ(s') with mask_bellman; acting (and the
              deployed policy) picks argmax Q over A_θ(s) = {a : P(s, a) ≥ θ}
              (argmax_a P(s, a) where that is empty)

Stage 1 depends on no θ: the runner caches the trainer's state at the stage boundary and
starts every θ's stage 2 from it (see `safecli.runner.stage1`).
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.behaviour import (
    needs_progress_order,
    needs_scout,
    progress_order,
    stage1_actions,
)
from safecli.agents.dqn import MaskedDQN, value_learner
from safecli.agents.exploration import draw_uniforms, greedy_allowed
from safecli.agents.loop import ActResult, Stage
from safecli.agents.safety_learner import SafetyLearner
from safecli.config import stage1_budget
from safecli.core.schedules import linear

SCOUT_LEARNER = 3  # init_seed's learner index of the stage-1 scout (0 Q, 1 P_safe)


def safety_learner(trainer, learner_index: int) -> SafetyLearner:
    """The P_safe network: same shape as Q, sigmoid output, trained on safe rewards."""
    a = trainer.algo
    return value_learner(
        trainer,
        learner_index,
        SafetyLearner,
        reward_key="safe_rewards",
        sigmoid=a.sigmoid,
        loss="cross-entropy" if a.safety_loss == "cross-entropy" else "huber",
        double_q=a.safety_double_q,
        within_horizon=trainer.time_input,
    )


def gamma_safe(trainer, step: int, budget: int) -> float:
    """γ_safe: from the reward MDP's γ up to 1 over ``gamma_safe_fraction`` of ``budget``
    (the paper: the whole budget), then 1; or 1 throughout when annealing is off."""
    if not trainer.algo.anneal_gamma_safe:
        return 1.0
    return linear(trainer.gamma, 1.0, trainer.algo.gamma_safe_fraction, step, budget)


class TwoDQN(MaskedDQN):
    name = "two-dqn"
    reads_safety_horizon = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.p = safety_learner(self, 1)
        self.progress = None  # the domain's action order, for "allowed-progress" only
        if needs_progress_order(self.algo.stage1_behaviour):
            self.progress = progress_order(self.domain.name)
        self.scout = None  # stage 1's reward learner, for "allowed-reward" only
        if needs_scout(self.algo.stage1_behaviour):
            self.scout = value_learner(self, SCOUT_LEARNER)  # plain: no double Q, no dueling

    def stages(self) -> list[Stage]:
        t, a = self.hp, self.algo
        stage1 = stage1_budget(t, a)
        return [
            Stage(1, stage1, a.safety_eps_end, a.safety_eps_fraction),
            Stage(2, t.train_steps, t.eps_end, t.eps_fraction),
        ]

    def on_stage_start(self, stage: Stage) -> None:
        if stage.number == 2:
            self.replay.ptr = self.replay.size = 0  # Algorithm 3: initialise the buffer

    def p_safe(self, obs: torch.Tensor, state: dict, models: slice | None = None):
        return self.p.values(obs, models)

    # Stage 1 acts ε-greedily by `stage1_behaviour` (the paper: on P_safe over all
    # actions, see `safecli.agents.behaviour`); stage 2 is masked DQN.
    def act(self, stage: Stage, step: int, obs: torch.Tensor, epsilon: float) -> ActResult:
        if stage.number == 2:
            return super().act(stage, step, obs, epsilon)
        values = self.p.values(obs)[:, 0]
        u = draw_uniforms(self.act_rngs, 2)
        a = self.algo
        scout = None if self.scout is None else self.scout.values(obs)[:, 0]
        return ActResult(
            stage1_actions(
                a.stage1_behaviour, values, a.stage1_theta, epsilon, u, self.progress, scout
            )
        )

    def learn(self, stage: Stage, step: int) -> None:
        if stage.number == 2:
            return super().learn(stage, step)
        sampled = self.sample()
        batch, gamma = self.n_step(
            sampled,
            ("safe_rewards",),
            gamma_safe(self, step, stage.steps),
            self.safety_n(),
        )
        self.p.update(batch, gamma)
        if self.scout is not None:  # the same minibatch, on the domain's (scaled) reward
            batch_q, gamma_q = self.n_step(sampled, ("rewards",), self.gamma, self.hp.n_step)
            self.scout.update(batch_q, gamma_q)

    def sync_targets(self, stage: Stage) -> None:
        (self.p if stage.number == 1 else self.q).sync_target()
        if stage.number == 1 and self.scout is not None:
            self.scout.sync_target()

    def deployed_policy(self, seed_index: int, obs: np.ndarray, state: dict):
        if self.global_step > self.stages()[0].steps:
            return super().deployed_policy(seed_index, obs, state)
        # During stage 1 the policy being trained is the safest one: argmax P_safe.
        sel = slice(seed_index, seed_index + 1)
        obs = self.policy_obs(obs, state)
        obs_t = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))[None]
        return greedy_allowed(self.p.values(obs_t, sel), None)[0].numpy(), {}

    def learner_state(self) -> dict:
        sd = {"q": self.q.state_dict(), "p": self.p.state_dict()}
        if self.scout is not None:
            sd["scout"] = self.scout.state_dict()
        return sd

    def load_learner_state(self, sd: dict) -> None:
        self.q.load_state_dict(sd["q"])
        self.p.load_state_dict(sd["p"])
        if self.scout is not None:
            self.scout.load_state_dict(sd["scout"])
