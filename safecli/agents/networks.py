"""Seed-stacked MLPs: N independent networks evaluated with one batched matmul per layer.

All parameters of all N networks live in one tensor ``flat[N, P]``; each layer's weight
and bias are views into it. One tensor means one optimiser call and one norm per step
(per-call overhead, not arithmetic, is what limits small networks on a CPU), and padding
``P`` to a multiple of 64 keeps every seed's slice aligned the same way whatever N is, so
vectorised kernels treat each seed's numbers identically: training N seeds stacked gives
each seed exactly the numbers it would get trained alone (checked in the tests).

Training does not go through autograd: `forward_train` keeps each layer's input and
`backward` writes the gradient of all N networks into one ``[N, P]`` tensor with the
kernels autograd would call (batched matmuls, ``threshold_backward``,
``sigmoid_backward``): autograd's gradient up to float rounding (tested), at a fraction
of its bookkeeping, which at widths of 64–128 costs more than the arithmetic.
"""

from __future__ import annotations

import math

import torch
from torch import nn

ALIGN = 64  # floats; a multiple of any SIMD width, so per-seed slices line up identically
NARROW = 16  # results with fewer columns than this (and more rows) use the transposed GEMM
# The overloads themselves: calling the packet (``torch.ops.aten.x``) resolves one per call.
_THRESHOLD_BACKWARD = torch.ops.aten.threshold_backward.default
_SIGMOID_BACKWARD = torch.ops.aten.sigmoid_backward.default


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
        # Never differentiated by autograd (see `backward`), so no gradient tracking at all.
        self.flat = nn.Parameter(torch.zeros(n_models, padded), requires_grad=False)
        # The whole stack's layer views, made once: every update writes ``flat`` in place.
        self._views = self._layer_views(self.flat)
        # …and their transposes, which the backward pass and the narrow head's GEMM read.
        self._views_t = [w.transpose(1, 2) for w, _ in self._views]
        self.reset_parameters(seeds)

    def twin(self) -> StackedMLP:
        """A copy with its own parameters (a target network)."""
        twin = StackedMLP(
            self.n_models,
            self.in_dim,
            self.hidden,
            self.out_dim,
            seeds=[0] * self.n_models,
            sigmoid=self.sigmoid,
        )
        twin.load_state_dict(self.state_dict())
        return twin

    def _layer_views(self, flat: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        n = flat.shape[0]
        return [
            (
                flat[:, w0 : w0 + fan_in * fan_out].view(n, fan_in, fan_out),
                flat[:, b0 : b0 + fan_out].view(n, 1, fan_out),
            )
            for (fan_in, fan_out), (w0, b0) in zip(self.shapes, self.offsets, strict=True)
        ]

    def layers(self, models: slice | None = None) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(W[N, in, out], b[N, 1, out]) views of each layer, for ``models`` of the stack."""
        return self._views if models is None else self._layer_views(self.flat[models])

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
        if models is None:
            return self._pass(x, self._views, None, self._views_t)
        return self._pass(x, self.layers(models), None)

    def forward_train(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The whole stack's output and what `backward` needs: each layer's input, then the
        output (for the sigmoid's derivative)."""
        inputs: list[torch.Tensor] = []
        out = self._pass(x, self._views, inputs, self._views_t)
        inputs.append(out)
        return out, inputs

    def _pass(self, x, layers, inputs: list[torch.Tensor] | None, w_t=None) -> torch.Tensor:
        last = len(layers) - 1
        for k, (w, b) in enumerate(layers):
            if inputs is not None:
                inputs.append(x)
            x = affine(x, w, b, None if w_t is None else w_t[k])
            if k < last:
                x = torch.relu(x)
        return torch.sigmoid(x) if self.sigmoid else x

    def backward(
        self, inputs: list[torch.Tensor], d_out: torch.Tensor, *, d_logits: bool = False
    ) -> torch.Tensor:
        """``d loss / d flat`` ``[N, P]`` from ``d loss / d output`` ``[N, B, out]``.

        ``inputs`` comes from `forward_train`. A layer's input is the previous layer's
        ReLU output, so it also gives the ReLU's derivative. ``d_logits``: ``d_out`` is
        already the derivative w.r.t. the sigmoid's input (as a cross-entropy gives it).
        """
        through_sigmoid = self.sigmoid and not d_logits
        dz = _SIGMOID_BACKWARD(d_out, inputs[-1]) if through_sigmoid else d_out
        grads: list[list[torch.Tensor]] = [[] for _ in self.shapes]
        for k in range(len(self.shapes) - 1, -1, -1):
            x = inputs[k]
            grads[k] = [matmul_tn(x, dz).reshape(dz.shape[0], -1), dz.sum(1)]
            if k > 0:
                dx = matmul(dz, self._views_t[k])
                dz = _THRESHOLD_BACKWARD(dx, x, 0)
        pieces = [g for layer in grads for g in layer]  # flat's order: W, b per layer
        pad = self.flat.shape[1] - self.n_params
        if pad:
            pieces.append(dz.new_zeros(dz.shape[0], pad))
        return torch.cat(pieces, dim=1)


def _narrow(rows: int, cols: int) -> bool:
    """A result MKL's batched GEMM is slow for: few columns, many rows (a Q-head's 4–6
    actions over a minibatch of 64). Its transpose, ``(bᵀ aᵀ)ᵀ``, is 3–4× faster at 8
    seeds (benchmarks/README.md)."""
    return cols < NARROW and rows > NARROW


def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a[N, M, K] @ b[N, K, O]`` by batched GEMM, in the faster of two layouts (`_narrow`).
    Either way each seed's product is computed alone, so stacking stays per-seed exact."""
    if _narrow(a.shape[-2], b.shape[-1]):
        return torch.bmm(b.transpose(1, 2), a.transpose(1, 2)).transpose(1, 2)
    return torch.bmm(a, b)


def matmul_tn(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``aᵀ @ b`` (a weight gradient), the kernels `matmul(a.transpose(1, 2), b)` calls
    without transposing ``a`` twice on the narrow path."""
    if _narrow(a.shape[-1], b.shape[-1]):
        return torch.bmm(b.transpose(1, 2), a).transpose(1, 2)
    return torch.bmm(a.transpose(1, 2), b)


def affine(
    x: torch.Tensor, w: torch.Tensor, b: torch.Tensor, w_t: torch.Tensor | None = None
) -> torch.Tensor:
    """``x @ w + b`` for a stack: one fused GEMM, or `matmul`'s layout for narrow results
    (``w_t``: ``w``'s transpose, where the caller keeps one)."""
    if _narrow(x.shape[-2], w.shape[-1]):
        if w_t is None:
            return matmul(x, w) + b
        return torch.bmm(w_t, x.transpose(1, 2)).transpose(1, 2) + b
    return torch.baddbmm(b, x, w)


def clip_per_model_(grad: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Clip each model's gradient (row of ``grad[N, P]``, in place) to L2 norm ``max_norm``.

    Same rule as ``torch.nn.utils.clip_grad_norm_`` applied to each seed on its own.
    Returns the per-model norms before clipping.
    """
    norms = torch.linalg.vector_norm(grad, dim=1)
    # ``(max_norm / (norms + 1e-6)).clamp(max=1)`` as torch evaluates it (a scalar over a
    # tensor is ``reciprocal() * scalar``), in place and without the Python operators.
    coef = norms.add(1e-6).reciprocal_().mul_(max_norm).clamp_(max=1.0)
    grad.mul_(coef.unsqueeze(1))
    return norms
