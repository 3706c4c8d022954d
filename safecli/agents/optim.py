"""Adam for one stacked parameter tensor, without ``torch.optim``'s per-call bookkeeping.

It runs the kernel ``torch.optim.Adam(fused=True)`` runs (``torch._fused_adam_``) on the
same state, so its numbers are torch's Adam's bit for bit (tested). What it drops is the
Python around that kernel (parameter groups, hooks, profiler scopes): ≈ 30 µs a call, a
few percent of a whole training step at these network sizes. Elementwise over
``[N, P]`` with ``P`` padded to 64 floats (see `safecli.agents.networks`), so each seed's
row is updated exactly as it would be alone.
"""

from __future__ import annotations

import torch


class StackedAdam:
    def __init__(
        self,
        param: torch.Tensor,
        *,
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ):
        self.param = param
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avg = torch.zeros_like(param)
        self.exp_avg_sq = torch.zeros_like(param)
        self.steps = torch.zeros((), dtype=torch.float32)  # a tensor, as the kernel wants

    def step(self, grad: torch.Tensor) -> None:
        """One Adam update of ``param`` (in place) with gradient ``grad``."""
        torch._foreach_add_([self.steps], 1)
        torch._fused_adam_(
            [self.param],
            [grad],
            [self.exp_avg],
            [self.exp_avg_sq],
            [],
            [self.steps],
            amsgrad=False,
            lr=self.lr,
            beta1=self.betas[0],
            beta2=self.betas[1],
            weight_decay=0.0,
            eps=self.eps,
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )

    def state_dict(self) -> dict:
        return {"exp_avg": self.exp_avg, "exp_avg_sq": self.exp_avg_sq, "step": self.steps}

    def load_state_dict(self, sd: dict) -> None:
        self.exp_avg.copy_(sd["exp_avg"])
        self.exp_avg_sq.copy_(sd["exp_avg_sq"])
        self.steps.copy_(sd["step"])
