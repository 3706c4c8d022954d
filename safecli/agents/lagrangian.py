"""Lagrangian DQN: the usual discrete-action baseline for a constrained MDP.

Maximise the return subject to ``P(unsafe in an episode) ≤ budget``. Beside the reward
critic ``Q_r`` a cost critic ``Q_c`` learns the expected cost (cost 1 on an unsafe
outcome, the ``info["cost"]`` of the gym envs; in the replay it is ``terminal − goal``, so
no new column is stored), discounted by ``cost_gamma`` (by default the reward's γ; at 1,
the probability of an unsafe end, which the constraint bounds). Both act and bootstrap through the
same policy, ``argmax_a Q_r(s, a) − λ·Q_c(s, a)``, so each critic evaluates the policy the
agent follows. ``λ ≥ 0`` rises by dual ascent after every finished episode:
``λ ← max(0, λ + lagrange_lr · (1[unsafe] − budget))``, a stochastic gradient of the
Lagrangian's dual on the measured unsafe rate. λ is in the domain's own reward units, like
Penalty DQN's ``penalty`` (a λ is the penalty it stands for): the critics learn scaled
rewards, so the values weigh ``Q_r − λ·reward_scale·Q_c``, and ``reward_scale``, a
learning-only knob, leaves λ's dynamics and meaning alone. Each seed has its own λ,
critics and minibatches (seed batching stays exact); with ``budget = 1`` λ never leaves 0
and this is DQN bit for bit.
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.dqn import DQN, value_learner
from safecli.agents.exploration import draw_uniforms, epsilon_greedy, greedy_allowed
from safecli.agents.learner import QLearner
from safecli.agents.loop import ActResult, Stage
from safecli.domains.base import UNSAFE


class ChosenActionQ(QLearner):
    """A Q-learner whose target bootstraps at given next actions (``next_actions[N, B]``)
    instead of its own argmax: both critics follow the Lagrangian policy."""

    next_actions: torch.Tensor | None = None

    def bootstrap(self, next_obs: torch.Tensor, next_allowed: torch.Tensor | None):
        if self.next_actions is None:
            return super().bootstrap(next_obs, next_allowed)
        next_q = self._q(self.target(next_obs))
        return next_q.gather(-1, self.next_actions[..., None]).squeeze(-1)


def lagrangian_values(q_r: torch.Tensor, q_c: torch.Tensor, lam: np.ndarray) -> torch.Tensor:
    """``Q_r − λ·Q_c`` with one λ per seed (the leading axis); λ = 0 leaves Q_r exactly."""
    lam_t = torch.from_numpy(np.asarray(lam, dtype=np.float32)).view(-1, *[1] * (q_r.dim() - 1))
    return q_r - lam_t * q_c


def dual_step(lam: float, unsafe: bool, budget: float, lr: float) -> float:
    """One episode's dual ascent step, projected onto λ ≥ 0."""
    return max(0.0, lam + lr * (float(unsafe) - budget))


class LagrangianDQN(DQN):
    name = "lagrangian-dqn"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        t = self.hp

        def critic(learner: int, reward_key: str, **loss) -> ChosenActionQ:
            return value_learner(
                self,
                learner,
                ChosenActionQ,
                reward_key=reward_key,
                double_q=t.double_q,
                dueling=t.dueling,
                **loss,
            )

        # Q_r is the reward learner (the same initial weights and TD loss as DQN's Q); the
        # cost critic's targets lie in [0, 1], where the Huber loss is the squared one.
        self.q = critic(0, "rewards", loss=t.q_loss, huber_delta=t.huber_delta)
        self.c = critic(2, "costs")
        self.lam = np.zeros(self.n)

    def lam_q(self) -> np.ndarray:
        """λ in the critics' (scaled) reward units, one per seed."""
        return self.lam * self.hp.reward_scale

    # -- acting: ε-greedy / greedy on Q_r − λ Q_c ----------------------------------------------
    def act(self, stage: Stage, step: int, obs: torch.Tensor, epsilon: float) -> ActResult:
        values = lagrangian_values(self.q.values(obs), self.c.values(obs), self.lam_q())[:, 0]
        u = draw_uniforms(self.act_rngs, 2)
        return ActResult(epsilon_greedy(values, None, epsilon, u[:, 0], u[:, 1]))

    def deployed_policy(self, seed_index: int, obs: np.ndarray, state: dict):
        sel = slice(seed_index, seed_index + 1)
        obs_t = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))[None]
        values = lagrangian_values(
            self.q.values(obs_t, sel), self.c.values(obs_t, sel), self.lam_q()[sel]
        )
        return greedy_allowed(values, None)[0].numpy(), {}

    # -- learning ---------------------------------------------------------------------------
    def next_actions(self, next_obs: torch.Tensor) -> torch.Tensor:
        """The Lagrangian policy's action at each next state (``[N, B]``): on the target
        networks, or the online ones with ``double_q`` (as DQN chooses its target action)."""
        if self.hp.double_q:
            q_r, q_c = self.q.values(next_obs), self.c.values(next_obs)
        else:
            q_r, q_c = self.q._q(self.q.target(next_obs)), self.c._q(self.c.target(next_obs))
        return lagrangian_values(q_r, q_c, self.lam_q()).argmax(-1)

    def learn(self, stage: Stage, step: int) -> None:
        raw, weights, idx = self.sample_for_q(stage, step)
        raw["costs"] = raw["terminals"] - raw["safe_rewards"]  # 1 exactly when unsafe
        batch, gamma = self.n_step(dict(raw), ("rewards", "costs"), self.gamma, self.hp.n_step)
        cost_batch, cost_gamma = batch, gamma
        if self.algo.cost_gamma is not None:  # the cost critic's own discount
            cost_batch, cost_gamma = self.n_step(
                dict(raw), ("costs",), self.algo.cost_gamma, self.hp.n_step
            )
        chosen = self.next_actions(batch["next_obs"])
        self.q.next_actions = self.c.next_actions = chosen
        self.q.update(batch, gamma, sample_weight=weights)
        self.reprioritise(idx)
        self.c.update(cost_batch, cost_gamma, sample_weight=weights)
        self.q.next_actions = self.c.next_actions = None

    def _log_step(self, acted: ActResult, result) -> None:
        super()._log_step(acted, result)
        a = self.algo
        for i in np.flatnonzero(result.done):
            self.lam[i] = dual_step(
                self.lam[i], result.outcome[i] == UNSAFE, a.budget, a.lagrange_lr
            )

    def sync_targets(self, stage: Stage) -> None:
        self.q.sync_target()
        self.c.sync_target()

    def learner_state(self) -> dict:
        lam = torch.from_numpy(self.lam.copy())
        return {"q": self.q.state_dict(), "c": self.c.state_dict(), "lambda": lam}

    def load_learner_state(self, sd: dict) -> None:
        self.q.load_state_dict(sd["q"])
        self.c.load_state_dict(sd["c"])
        self.lam = sd["lambda"].numpy().copy()
