"""A seed-stacked Q-learner: online and target networks, Adam, the TD loss.

The same class learns the reward Q-function (``reward_key="rewards"``, Huber loss) and
P_safe on the safety MDP (``reward_key="safe_rewards"``, sigmoid output, γ_safe → 1):
the paper's point is that P_safe *is* a Q-function of a modified MDP.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from safecli.agents.networks import StackedMLP, per_model_grad_clip_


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
    ):
        self.online = StackedMLP(n, obs_dim, hidden, n_actions, seeds=init_seeds, sigmoid=sigmoid)
        self.target = copy.deepcopy(self.online)
        for p in self.target.parameters():
            p.requires_grad_(False)
        # Fused Adam on the one aligned parameter tensor: fast and still per-seed exact.
        self.optimizer = torch.optim.Adam([self.online.flat], lr=lr, fused=True)
        self.reward_key = reward_key
        self.grad_clip = grad_clip

    @torch.no_grad()
    def values(self, obs: torch.Tensor, models: slice | None = None) -> torch.Tensor:
        """``obs[N, B, d] → [N, B, A]`` from the online network."""
        return self.online(obs, models)

    def td_loss(
        self,
        batch: dict[str, torch.Tensor],
        gamma: float,
        next_allowed: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Per-seed mean Huber TD loss, shape ``[N]``.

        Terminal transitions (goal/unsafe) do not bootstrap; time-limit cuts do.
        ``next_allowed`` restricts the target's max to the mask's allowed next actions.
        """
        q = self.online(batch["obs"]).gather(-1, batch["actions"][..., None]).squeeze(-1)
        with torch.no_grad():
            next_q = self.target(batch["next_obs"])
            if next_allowed is not None:
                next_q = next_q.masked_fill(~next_allowed, float("-inf"))
            best = next_q.max(-1).values
            if next_allowed is not None:  # a row with nothing allowed bootstraps 0
                best = torch.where(torch.isfinite(best), best, torch.zeros_like(best))
            y = batch[self.reward_key] + gamma * (1.0 - batch["terminals"]) * best
        return F.smooth_l1_loss(q, y, reduction="none").mean(-1)

    def step(self, loss_per_seed: torch.Tensor) -> None:
        """One Adam step on the sum of per-seed losses (seeds do not interact)."""
        self.optimizer.zero_grad(set_to_none=True)
        loss_per_seed.sum().backward()
        self.clip_and_step()

    def clip_and_step(self) -> None:
        per_model_grad_clip_(self.online.flat, self.grad_clip)
        self.optimizer.step()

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
