"""Choosing actions: ε-greedy restricted to a safe action set (Algorithm 1).

Every seed draws the same uniforms every step whatever the mask says, so its random
stream — and with θ = 0 its actions — are exactly those of unmasked DQN.
"""

from __future__ import annotations

import numpy as np
import torch


def draw_uniforms(rngs: list[np.random.Generator], k: int) -> np.ndarray:
    """``[N, k]`` uniforms in [0, 1), one row from each seed's own generator."""
    out = np.empty((len(rngs), k))
    for i, rng in enumerate(rngs):  # each seed's own draw, written in place (no np.stack)
        rng.random(k, out=out[i])
    return out


def greedy_allowed(values: torch.Tensor, allowed: torch.Tensor | None) -> torch.Tensor:
    """argmax of ``values[..., A]`` over the allowed actions only."""
    if allowed is None:
        return values.argmax(-1)
    return values.masked_fill(~allowed, float("-inf")).argmax(-1)


def epsilon_greedy(
    values: torch.Tensor,
    allowed: torch.Tensor | None,
    epsilon: float,
    u_explore: np.ndarray,
    u_pick: np.ndarray,
) -> np.ndarray:
    """Per row: with probability ε a uniform draw among allowed actions, else the best one.

    ``u_explore`` and ``u_pick`` are that row's uniforms; the random pick is the
    ``floor(u_pick · k)``-th allowed action, where ``k`` is the number allowed.
    """
    greedy = greedy_allowed(values, allowed).numpy()
    n_actions = values.shape[-1]
    if allowed is None:  # every action allowed: the kth allowed action is action k
        random_pick = np.minimum((u_pick * n_actions).astype(np.int64), n_actions - 1)
        return np.where(u_explore < epsilon, random_pick, greedy).astype(np.int64)
    allowed_np = allowed.numpy()
    counts = allowed_np.sum(-1)
    kth = np.minimum((u_pick * counts).astype(np.int64), counts - 1)
    # index of the kth True in each row
    cum = np.cumsum(allowed_np, axis=-1)
    random_pick = (cum <= kth[:, None]).sum(-1)
    return np.where(u_explore < epsilon, random_pick, greedy).astype(np.int64)
