"""Standard DQN, seed-batched (target network, replay, ε-greedy, Huber loss, grad clipping).

Reads top to bottom: settings come from `TrainSettings`; `act` is ε-greedy on Q;
`learn` samples each seed's minibatch and takes one Adam step on the TD loss.
`MaskedDQN` is the same learner exploring only among a safety mask's allowed actions
(Algorithm 1): VI-DQN and Two-DQN's second stage are thin subclasses of it.

In the paper's terms, per seed and minibatch (Q̄ the target network, synced every
``target_update`` steps; ℓ the Huber loss)::

    L_Q = mean ℓ(Q(s,a) − [r + γ (1 − done) max_{a' ∈ A(s')} Q̄(s', a')])

``A(s')`` every action (DQN), or for `MaskedDQN` with mask_bellman the safe set
``A_θ(s') = {a' : P_safe(s', a') ≥ θ}``. Acting is ε-greedy on Q over A_θ(s) (every action
for DQN), argmax_a P_safe(s, a) where A_θ(s) is empty. The gradient of L_Q is written by
hand (`QLearner.td_gradient`); `learner.reference_td_gradient` is L_Q for autograd, and
tests/test_learner_math.py checks that they agree.
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.exploration import draw_uniforms, epsilon_greedy, greedy_allowed
from safecli.agents.learner import QLearner
from safecli.agents.loop import ActResult, SeedBatchTrainer, Stage
from safecli.agents.mask_rules import allowed_by_rule
from safecli.core.schedules import linear
from safecli.core.seeding import init_seed


def value_learner(trainer, learner_index: int, cls=QLearner, **options) -> QLearner:
    """A seed-stacked Q-network of the trainer's shape and optimiser settings, initialised
    from its own seeds (``learner_index``: see `init_seed`); ``options`` go to ``cls``."""
    t = trainer.hp
    return cls(
        trainer.n,
        trainer.obs_dim,
        trainer.n_actions,
        t.hidden,
        lr=t.lr,
        init_seeds=[init_seed(s, learner_index) for s in trainer.seeds],
        grad_clip=t.grad_clip,
        **options,
    )


def reward_learner_options(t) -> dict:
    """The reward learner's switches of training settings ``t`` (its TD loss, its DQN
    variants)."""
    return {
        "loss": t.q_loss,
        "huber_delta": t.huber_delta,
        "double_q": t.double_q,
        "dueling": t.dueling,
    }


class DQN(SeedBatchTrainer):
    name = "dqn"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.q = value_learner(self, 0, **reward_learner_options(self.hp))

    def stages(self) -> list[Stage]:
        t = self.hp
        return [Stage(1, t.train_steps, t.eps_end, t.eps_fraction)]

    # -- acting ---------------------------------------------------------------------------
    def p_safe(self, obs: torch.Tensor, state: dict, models: slice | None = None):
        """P_safe of the rows, ``[N, B, A]``; None where the algorithm does not mask."""
        return None

    def mask(self, obs: torch.Tensor, state: dict, models: slice | None = None, theta=None):
        """(allowed bool[N, B, A], fallback bool[N, B]) or (None, None)."""
        p = self.p_safe(obs, state, models)
        if p is None:
            return None, None
        p = p.numpy() if isinstance(p, torch.Tensor) else np.asarray(p)
        theta = self.theta if theta is None else theta
        return allowed_by_rule(p, theta, self.algo.mask_rule)

    def act(self, stage: Stage, step: int, obs: torch.Tensor, epsilon: float) -> ActResult:
        values = self.q.values(obs).select(1, 0)
        u = draw_uniforms(self.act_rngs, 2)
        allowed, fallback = self.mask(obs, self.sim.state)
        allowed_t = None if allowed is None else torch.from_numpy(allowed[:, 0])
        actions = epsilon_greedy(values, allowed_t, epsilon, u[:, 0], u[:, 1])
        return ActResult(
            actions,
            None if allowed is None else allowed[:, 0],
            None if fallback is None else fallback[:, 0],
        )

    def deployed_policy(self, seed_index: int, obs: np.ndarray, state: dict):
        sel = slice(seed_index, seed_index + 1)
        obs = self.policy_obs(obs, state)
        obs_t = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))[None]
        values = self.q.values(obs_t, sel)
        allowed, fallback = self.mask(obs_t, state, sel)
        allowed_t = None if allowed is None else torch.from_numpy(allowed)
        actions = greedy_allowed(values, allowed_t)[0].numpy()
        info = {}
        if allowed is not None:
            info = {"fallback": fallback[0], "removed": self.n_actions - allowed[0].sum(-1)}
        return actions, info

    # -- learning -------------------------------------------------------------------------
    def sample(self) -> dict[str, torch.Tensor]:
        idx = self.replay.sample_indices(self.replay_rngs, self.hp.batch_size)
        return self.replay.gather(idx)

    def sample_for_q(self, stage: Stage, step: int):
        """The reward learner's minibatch: (batch, importance weights or None, indices or
        None); prioritised where ``prioritized`` is on, else `sample`'s uniform one."""
        if not self.hp.prioritized:
            return self.sample(), None, None
        beta = linear(self.hp.per_beta, 1.0, 1.0, step, stage.steps)
        idx, weights = self.replay.sample_prioritized(self.replay_rngs, self.hp.batch_size, beta)
        return self.replay.gather(idx), weights, idx

    def reprioritise(self, idx: torch.Tensor | None) -> None:
        """After a prioritised Q step: the sampled transitions' new priorities |δ|."""
        if idx is not None:
            self.replay.priorities.update(idx.numpy(), self.q.last_td_error.numpy())

    def learn(self, stage: Stage, step: int) -> None:
        batch, weights, idx = self.sample_for_q(stage, step)
        batch, gamma = self.n_step(batch, ("rewards",), self.gamma, self.hp.n_step)
        next_allowed = batch.get("next_allowed") if self.algo.mask_bellman else None
        self.q.update(batch, gamma, next_allowed, sample_weight=weights)
        self.reprioritise(idx)

    def sync_targets(self, stage: Stage) -> None:
        self.q.sync_target()

    def learner_state(self) -> dict:
        return {"q": self.q.state_dict()}

    def load_learner_state(self, sd: dict) -> None:
        self.q.load_state_dict(sd["q"])


class MaskedDQN(DQN):
    """DQN whose exploration and deployed policy keep to ``{a : P_safe(s, a) ≥ θ}``."""

    name = "masked-dqn"

    def next_allowed(self, stage: Stage, obs: torch.Tensor):
        if not self.algo.mask_bellman:
            return None
        allowed, _ = self.mask(obs, self.sim.state)
        return allowed[:, 0]
