"""A seed-stacked Q-learner: online and target networks, Adam, the TD loss.

The same class learns the reward Q-function (``reward_key="rewards"``, Huber loss) and
P_safe on the safety MDP (``reward_key="safe_rewards"``, sigmoid output, γ_safe → 1):
the paper's point is that P_safe *is* a Q-function of a modified MDP.
"""

from __future__ import annotations

import torch

from safecli.agents.networks import StackedMLP, clip_per_model_
from safecli.agents.optim import StackedAdam


class QLearner:
    def __init__(
        self,
        n: int,
        obs_dim: int,
        n_actions: int,
        hidden: tuple[int, ...],
        *,
        lr: float,
        init_seeds: list[int],
        reward_key: str = "rewards",
        sigmoid: bool = False,
        grad_clip: float = 10.0,
        loss: str = "huber",
    ):
        if loss not in ("huber", "cross-entropy") or (loss == "cross-entropy" and not sigmoid):
            raise ValueError(f"loss {loss!r}: 'huber', or 'cross-entropy' with a sigmoid output")
        self.online = StackedMLP(n, obs_dim, hidden, n_actions, seeds=init_seeds, sigmoid=sigmoid)
        self.target = self.online.twin()
        self.optimizer = StackedAdam(self.online.flat, lr=lr)
        self.reward_key = reward_key
        self.grad_clip = grad_clip
        self.loss = loss

    def values(self, obs: torch.Tensor, models: slice | None = None) -> torch.Tensor:
        """``obs[N, B, d] → [N, B, A]`` from the online network."""
        return self.online(obs, models)

    def td_gradient(
        self,
        batch: dict[str, torch.Tensor],
        gamma: float,
        next_allowed: torch.Tensor | None = None,
        weight: float = 1.0,
    ) -> torch.Tensor:
        """``[N, P]``: the gradient w.r.t. ``online.flat`` of ``weight · Σ_seeds L_seed``, where
        ``L_seed`` is the mean Huber loss of ``Q(s, a)`` against ``r + γ·max_a' Q_target(s', a')``
        (or, with ``loss="cross-entropy"``, the mean binary cross-entropy of the sigmoid
        output against that target, a probability for P_safe).

        Terminal transitions (goal/unsafe) do not bootstrap; time-limit cuts do.
        ``next_allowed`` restricts the target's max to the mask's allowed next actions.
        The gradient is computed by hand (see `StackedMLP.backward`): autograd's up to rounding.
        """
        out, inputs = self.online.forward_train(batch["obs"])
        actions = batch["actions"][..., None]
        q = out.gather(-1, actions).squeeze(-1)
        next_q = self.target(batch["next_obs"])
        if next_allowed is not None:
            next_q = next_q.masked_fill(~next_allowed, float("-inf"))
        best = next_q.max(-1).values
        if next_allowed is not None:  # a row with nothing allowed bootstraps 0
            best = torch.where(torch.isfinite(best), best, torch.zeros_like(best))
        y = batch[self.reward_key] + gamma * (1.0 - batch["terminals"]) * best
        coef = torch.tensor(weight, dtype=q.dtype) / q.shape[-1]  # the batch mean's 1/B
        if self.loss == "cross-entropy":
            # d BCE(sigmoid(z), y) / dz = sigmoid(z) - y: no vanishing factor near 0 or 1.
            d_q = (q - y).mul_(coef)
        else:
            # d Huber(q - y) / dq = clamp(q - y, -1, 1).
            d_q = (q - y).clamp_(-1.0, 1.0).mul_(coef)
        d_out = torch.zeros_like(out).scatter_(-1, actions, d_q[..., None])
        return self.online.backward(inputs, d_out, d_logits=self.loss == "cross-entropy")

    def update(
        self,
        batch: dict[str, torch.Tensor],
        gamma: float,
        next_allowed: torch.Tensor | None = None,
    ) -> None:
        """One TD step for every seed: gradient, per-seed clipping, Adam."""
        self.apply(self.td_gradient(batch, gamma, next_allowed))

    def apply(self, grad: torch.Tensor) -> None:
        """Clip each seed's gradient (rows of ``grad``, in place), then one Adam step."""
        clip_per_model_(grad, self.grad_clip)
        self.optimizer.step(grad)

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    def state_dict(self) -> dict:
        return {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.online.load_state_dict(sd["online"])
        self.target.load_state_dict(sd["target"])
        self.optimizer.load_state_dict(sd["optimizer"])
