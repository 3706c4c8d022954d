"""Joint-DQN: P_safe and Q learned together (Algorithm 4, eq. 6).

One replay buffer feeds both networks; the loss is ``λ·(P_safe TD)² + (Q TD)²``. Acting:
with probability β the candidate set is every action, otherwise the safe set of the
current P_safe at θ; β decays linearly from 1 to 0; the action is ε-greedy on Q among the
candidates (with ``mask_after_goals = G``, every action for a seed until its G-th training
goal). That is §5.2's reading of "with probability β"; ``beta_action = "uniform"`` takes
Algorithm 4's instead: with probability β an action drawn uniformly from every action.
With β = 0 (the deployed policy) it is a masked DQN like Two-DQN's stage 2.

Per seed and minibatch (each term is `learner.reference_td_gradient`'s loss, the
hand-written gradients are tested against it)::

    L = λ · mean (P(s,a) − [r_safe + γ_safe (1 − done) max_{a'} P̄(s', a')])²
          + mean ℓ(Q(s,a) − [r + γ (1 − done) max_{a' ∈ A(s')} Q̄(s', a')])

with ``A(s')`` every action, or ``A_θ(s') = {a' : P(s', a') ≥ θ}`` with mask_bellman, and
``(·)²`` the Huber loss (½x² for the |TD| ≤ 1 a probability target has) or the sigmoid's
cross-entropy. `learn` takes each network's term by hand; `reference_joint_gradient` is
the same L differentiated by autograd, which the tests compare with what `learn` applies.
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.dqn import MaskedDQN
from safecli.agents.exploration import draw_uniforms, epsilon_greedy
from safecli.agents.learner import reference_td_loss
from safecli.agents.loop import ActResult, Stage
from safecli.agents.two_stage import gamma_safe, safety_learner
from safecli.core.schedules import linear


class JointDQN(MaskedDQN):
    name = "joint-dqn"
    reads_safety_horizon = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.p = safety_learner(self, 1)

    def p_safe(self, obs: torch.Tensor, state: dict, models: slice | None = None):
        return self.p.values(obs, models)

    def beta(self, step: int, budget: int) -> float:
        return linear(1.0, 0.0, self.algo.beta_fraction, step, budget)

    def act(self, stage: Stage, step: int, obs: torch.Tensor, epsilon: float) -> ActResult:
        values = self.q.values(obs)[:, 0]
        u = draw_uniforms(self.act_rngs, 3)
        allowed, fallback = self.mask(obs, self.sim.state)
        allowed, fallback = allowed[:, 0], fallback[:, 0]
        unmasked = u[:, 2] < self.beta(step, stage.steps)
        if self.algo.mask_after_goals:  # no mask for a seed before its G-th training goal
            unmasked |= self.goals_reached < self.algo.mask_after_goals
        allowed = np.where(unmasked[:, None], True, allowed)
        fallback = fallback & ~unmasked
        actions = epsilon_greedy(values, torch.from_numpy(allowed), epsilon, u[:, 0], u[:, 1])
        if self.algo.beta_action == "uniform":  # Algorithm 4: a uniform action where β drew
            uniform = np.minimum((u[:, 1] * self.n_actions).astype(np.int64), self.n_actions - 1)
            actions = np.where(unmasked, uniform, actions)
        return ActResult(actions, allowed, fallback)

    def learn(self, stage: Stage, step: int) -> None:
        sampled, weights, idx = self.sample_for_q(stage, step)
        batch, gamma_q = self.n_step(sampled, ("rewards",), self.gamma, self.hp.n_step)
        next_allowed = batch.get("next_allowed") if self.algo.mask_bellman else None
        # λ·L_P + L_Q: the two networks share no parameters, so each gets its own term's
        # gradient (the P_safe one weighted by λ) and its own clipped Adam step. With
        # prioritised replay both losses carry the importance weights of the shared batch.
        grad_q = self.q.td_gradient(batch, gamma_q, next_allowed, sample_weight=weights)
        gamma_p = gamma_safe(self, step, stage.steps)
        batch_p, gamma_p = self.n_step(sampled, ("safe_rewards",), gamma_p, self.safety_n())
        grad_p = self.p.td_gradient(
            batch_p, gamma_p, weight=self.algo.lambda_safe, sample_weight=weights
        )
        self.q.apply(grad_q)
        self.p.apply(grad_p)
        self.reprioritise(idx)

    def sync_targets(self, stage: Stage) -> None:
        self.q.sync_target()
        self.p.sync_target()

    def learner_state(self) -> dict:
        return {"q": self.q.state_dict(), "p": self.p.state_dict()}

    def load_learner_state(self, sd: dict) -> None:
        self.q.load_state_dict(sd["q"])
        self.p.load_state_dict(sd["p"])


def reference_joint_gradient(trainer: JointDQN, batch_q, gamma_q, next_allowed, batch_p, gamma_p):
    """Autograd of eq. 6, ``L = λ·L_P + L_Q`` summed over seeds, w.r.t. the Q network's and
    the P_safe network's online parameters: ``(grad_Q, grad_P)``. Tests only."""
    flat_q = trainer.q.online.flat.detach().clone().requires_grad_(True)
    flat_p = trainer.p.online.flat.detach().clone().requires_grad_(True)
    loss_q = reference_td_loss(trainer.q, flat_q, batch_q, gamma_q, next_allowed)
    loss_p = reference_td_loss(trainer.p, flat_p, batch_p, gamma_p, None)
    (trainer.algo.lambda_safe * loss_p + loss_q).sum().backward()
    return flat_q.grad, flat_p.grad
