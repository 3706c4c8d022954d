"""The dueling head (Wang et al. 2016) on a stacked MLP: the output layer gives
``[V, A_1 … A_n]`` and ``Q_i = V + A_i - mean_k A_k``.

Only the output layer is split (the streams share the hidden trunk), as in the paper's
lab's DQN library. `backward` maps ``d loss / d Q`` to ``d loss / d [V, A]`` so the
network's hand-written backward pass runs unchanged:
``dV = Σ_i dQ_i`` and ``dA_j = dQ_j - mean_i dQ_i``.
"""

from __future__ import annotations

import torch


def combine(out: torch.Tensor) -> torch.Tensor:
    """``[..., 1 + n] → [..., n]``: Q from the value and advantage columns."""
    value, adv = out[..., :1], out[..., 1:]
    return value + (adv - adv.mean(-1, keepdim=True))


def backward(d_q: torch.Tensor) -> torch.Tensor:
    """``d loss / d Q [..., n] → d loss / d out [..., 1 + n]``."""
    return torch.cat([d_q.sum(-1, keepdim=True), d_q - d_q.mean(-1, keepdim=True)], -1)
