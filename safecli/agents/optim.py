"""Adam for one stacked parameter tensor, without ``torch.optim``'s per-call bookkeeping.

It runs the kernel ``torch.optim.Adam(fused=True)`` runs (``torch._fused_adam_``) on the
same state, so its numbers are torch's Adam's bit for bit (tested). What it drops is the
Python around that kernel (parameter groups, hooks, profiler scopes): ≈ 30 µs a call, a
few percent of a whole training step at these network sizes. Elementwise over
``[N, P]`` with ``P`` padded to 64 floats (see `safecli.agents.networks`), so each seed's
row is updated exactly as it would be alone.

``torch._fused_adam_`` is a private kernel: where a torch build lacks it, `step` runs
torch's public single-tensor Adam formula instead (`plain_adam_step`, the numbers of
``torch.optim.Adam(foreach=False)``, which differ from the fused kernel's in the last
bits). `KERNEL` says which one this process uses; every run records it.
"""

from __future__ import annotations

import torch

KERNEL = "fused" if hasattr(torch, "_fused_adam_") else "plain"


def plain_adam_step(param, grad, exp_avg, exp_avg_sq, step: float, lr, beta1, beta2, eps):
    """One Adam update as ``torch.optim.Adam(foreach=False, fused=False)`` computes it."""
    exp_avg.lerp_(grad, 1 - beta1)
    exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
    bias_correction1 = 1 - beta1**step
    bias_correction2_sqrt = (1 - beta2**step) ** 0.5
    denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(eps)
    param.addcdiv_(exp_avg, denom, value=-lr / bias_correction1)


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
        self.kernel = KERNEL

    def step(self, grad: torch.Tensor) -> None:
        """One Adam update of ``param`` (in place) with gradient ``grad``."""
        torch._foreach_add_([self.steps], 1)
        if self.kernel == "plain":
            b1, b2 = self.betas
            step = float(self.steps)
            plain_adam_step(
                self.param, grad, self.exp_avg, self.exp_avg_sq, step, self.lr, b1, b2, self.eps
            )
            return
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
