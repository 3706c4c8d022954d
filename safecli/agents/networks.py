"""Seed-stacked MLPs: N independent networks evaluated with one batched matmul per layer.

Parameters have a leading seed dimension ``[N, ...]``. Because every operation (matmul,
ReLU, the loss, Adam) acts on each seed's slice alone, training N seeds stacked gives each
seed exactly the numbers it would get trained alone (checked in the tests, one thread).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class StackedMLP(nn.Module):
    """``N`` MLPs ``in_dim → hidden… → out_dim`` (ReLU), optional sigmoid on the output."""

    def __init__(
        self,
        n_models: int,
        in_dim: int,
        hidden: tuple[int, ...],
        out_dim: int,
        *,
        seeds: list[int],
        sigmoid: bool = False,
    ):
        super().__init__()
        if len(seeds) != n_models:
            raise ValueError("one init seed per model")
        self.n_models, self.in_dim, self.out_dim = n_models, in_dim, out_dim
        self.hidden = tuple(hidden)
        self.sigmoid = sigmoid
        sizes = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            self.weights.append(nn.Parameter(torch.empty(n_models, fan_in, fan_out)))
            self.biases.append(nn.Parameter(torch.empty(n_models, 1, fan_out)))
        self.reset_parameters(seeds)

    @torch.no_grad()
    def reset_parameters(self, seeds: list[int]) -> None:
        """PyTorch's ``nn.Linear`` default init, drawn per model from its own generator."""
        for i, seed in enumerate(seeds):
            g = torch.Generator().manual_seed(int(seed))
            for w, b in zip(self.weights, self.biases, strict=True):
                bound = 1.0 / math.sqrt(w.shape[1])
                w[i].uniform_(-bound, bound, generator=g)
                b[i].uniform_(-bound, bound, generator=g)

    def forward(self, x: torch.Tensor, models: slice | None = None) -> torch.Tensor:
        """``x[N, B, in] → [N, B, out]``; ``models`` evaluates a slice of the stack only."""
        sel = models if models is not None else slice(None)
        n_layers = len(self.weights)
        for k in range(n_layers):
            x = torch.baddbmm(self.biases[k][sel], x, self.weights[k][sel])
            if k < n_layers - 1:
                x = torch.relu(x)
        return torch.sigmoid(x) if self.sigmoid else x

    def per_model_state(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.state_dict().items()}


def per_model_grad_clip_(params: list[torch.Tensor], max_norm: float) -> torch.Tensor:
    """Clip each model's gradient (its slice along dim 0 of every tensor) to ``max_norm``.

    Same rule as ``torch.nn.utils.clip_grad_norm_`` applied to each seed on its own.
    Returns the per-model norms before clipping.
    """
    grads = [p.grad for p in params if p.grad is not None]
    sq = sum(g.pow(2).flatten(1).sum(1) for g in grads)
    norms = sq.sqrt()
    coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(coef.view(-1, *([1] * (g.dim() - 1))))
    return norms
