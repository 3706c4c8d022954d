"""Seed-stacked MLPs: N independent networks evaluated with one batched matmul per layer.

All parameters of all N networks live in one tensor ``flat[N, P]``; each layer's weight
and bias are views into it. One tensor means one optimiser call and one norm per step
(per-call overhead, not arithmetic, is what limits small networks on a CPU), and padding
``P`` to a multiple of 64 keeps every seed's slice aligned the same way whatever N is, so
vectorised kernels treat each seed's numbers identically: training N seeds stacked gives
each seed exactly the numbers it would get trained alone (checked in the tests).
"""

from __future__ import annotations

import math

import torch
from torch import nn

ALIGN = 64  # floats; a multiple of any SIMD width, so per-seed slices line up identically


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
        self.shapes = list(zip(sizes[:-1], sizes[1:], strict=True))
        self.offsets = []
        offset = 0
        for fan_in, fan_out in self.shapes:
            self.offsets.append((offset, offset + fan_in * fan_out))
            offset += fan_in * fan_out + fan_out
        self.n_params = offset
        padded = ALIGN * math.ceil(offset / ALIGN)
        self.flat = nn.Parameter(torch.zeros(n_models, padded))
        self.reset_parameters(seeds)

    def layers(self, models: slice | None = None):
        """(W[N, in, out], b[N, 1, out]) views of each layer, for ``models`` of the stack."""
        flat = self.flat if models is None else self.flat[models]
        n = flat.shape[0]
        for (fan_in, fan_out), (w0, b0) in zip(self.shapes, self.offsets, strict=True):
            yield (
                flat[:, w0 : w0 + fan_in * fan_out].view(n, fan_in, fan_out),
                flat[:, b0 : b0 + fan_out].view(n, 1, fan_out),
            )

    @torch.no_grad()
    def reset_parameters(self, seeds: list[int]) -> None:
        """PyTorch's ``nn.Linear`` default init, drawn per model from its own generator."""
        for i, seed in enumerate(seeds):
            g = torch.Generator().manual_seed(int(seed))
            for w, b in self.layers(slice(i, i + 1)):
                bound = 1.0 / math.sqrt(w.shape[1])
                w.uniform_(-bound, bound, generator=g)
                b.uniform_(-bound, bound, generator=g)

    def forward(self, x: torch.Tensor, models: slice | None = None) -> torch.Tensor:
        """``x[N, B, in] → [N, B, out]``; ``models`` evaluates a slice of the stack only."""
        last = len(self.shapes) - 1
        for k, (w, b) in enumerate(self.layers(models)):
            x = torch.baddbmm(b, x, w)
            if k < last:
                x = torch.relu(x)
        return torch.sigmoid(x) if self.sigmoid else x


def per_model_grad_clip_(flat: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Clip each model's gradient (row of ``flat.grad``) to L2 norm ``max_norm``.

    Same rule as ``torch.nn.utils.clip_grad_norm_`` applied to each seed on its own.
    Returns the per-model norms before clipping.
    """
    grad = flat.grad
    norms = torch.linalg.vector_norm(grad, dim=1)
    coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    grad.mul_(coef[:, None])
    return norms
