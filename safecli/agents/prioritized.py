"""Proportional prioritised replay (Schaul et al. 2016), one sum tree per seed.

A transition's sampling probability is ``p_i^α / Σ_k p_k^α`` with ``p_i = |δ_i| + ε`` (its
latest TD error); new transitions get the largest priority seen so far, so each is
sampled at least once soon. The loss is weighted by ``(size · P(i))^-β``, normalised by
the batch's largest weight, with β rising linearly to 1 over the budget.

Per-seed exactness (seed batching): every seed has its own row of the tree, draws from its
own generator, and the vectorised tree operations act on each row alone, so a seed's
samples do not depend on which seeds share the batch.
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.replay import StackedReplay

EPS = 1e-6  # keeps a zero-error transition sampleable


class SumTrees:
    """``n`` sum trees over ``capacity`` leaves each (float64, a row per seed)."""

    def __init__(self, n: int, capacity: int, alpha: float):
        self.n, self.alpha = n, alpha
        self.leaves = 1 << max(0, int(np.ceil(np.log2(capacity))))
        self.tree = np.zeros((n, 2 * self.leaves))
        self.max_priority = np.ones(n)  # of |δ| + ε, before the exponent
        self._rows = np.arange(n)[:, None]

    def clear(self) -> None:
        self.tree[:] = 0.0
        self.max_priority[:] = 1.0

    def set(self, idx: np.ndarray, priority: np.ndarray) -> None:
        """Leaves ``idx[N, K]`` get ``priority[N, K] ** α``; their ancestors are recomputed."""
        node = idx + self.leaves
        self.tree[self._rows, node] = priority**self.alpha
        for _ in range(self.leaves.bit_length() - 1):
            node = node // 2
            self.tree[self._rows, node] = (
                self.tree[self._rows, 2 * node] + self.tree[self._rows, 2 * node + 1]
            )

    def add(self, slot: int) -> None:
        """A new transition at ``slot`` of every seed's buffer, at the largest priority."""
        idx = np.full((self.n, 1), slot)
        self.set(idx, self.max_priority[:, None])

    def sample(self, rngs: list[np.random.Generator], batch: int, size: int):
        """Per seed, ``batch`` leaves drawn proportionally to priority, one from each of
        ``batch`` equal slices of the total mass; returns (idx[N, B], probability[N, B])."""
        total = self.tree[:, 1]
        u = np.stack([rng.random(batch) for rng in rngs])
        mass = (np.arange(batch)[None] + u) / batch * total[:, None]
        node = np.ones((self.n, batch), dtype=np.int64)
        while node[0, 0] < self.leaves:
            left = 2 * node
            left_mass = self.tree[self._rows, left]
            go_right = mass > left_mass
            mass = np.where(go_right, mass - left_mass, mass)
            node = np.where(go_right, left + 1, left)
        idx = np.minimum(node - self.leaves, size - 1)  # rounding at the very end of the mass
        prob = self.tree[self._rows, idx + self.leaves] / total[:, None]
        return idx, prob

    def update(self, idx: np.ndarray, td_error: np.ndarray) -> None:
        priority = np.abs(td_error) + EPS
        self.max_priority = np.maximum(self.max_priority, priority.max(1))
        self.set(idx, priority)

    def state_dict(self) -> dict:
        return {"tree": torch.from_numpy(self.tree.copy()), "max": self.max_priority.tolist()}

    def load_state_dict(self, sd: dict) -> None:
        self.tree[:] = sd["tree"].numpy()
        self.max_priority = np.asarray(sd["max"], dtype=np.float64)


def importance_weights(prob: np.ndarray, size: int, beta: float) -> torch.Tensor:
    """``(size · P(i))^-β`` over each seed's batch maximum: ``[N, B]`` float32."""
    w = (size * prob) ** (-beta)
    return torch.from_numpy((w / w.max(1, keepdims=True)).astype(np.float32))


class PrioritizedReplay(StackedReplay):
    """`StackedReplay` with a sum tree per seed over its slots (the reward learner's
    sampling; uniform `sample_indices` stays available, e.g. for Two-DQN's stage 1)."""

    def __init__(self, *args, alpha: float, **kwargs):
        super().__init__(*args, **kwargs)
        self.priorities = SumTrees(self.n, self.capacity, alpha)

    def add(self, *args, **kwargs):
        if self.size == 0:  # a fresh buffer (also Two-DQN's stage 2): no stale priorities
            self.priorities.clear()
        slot = self.ptr
        super().add(*args, **kwargs)
        self.priorities.add(slot)

    def sample_prioritized(self, rngs, batch_size: int, beta: float):
        """(idx[N, B] tensor, importance weights[N, B]) for the reward learner."""
        idx, prob = self.priorities.sample(rngs, batch_size, self.size)
        return torch.from_numpy(idx), importance_weights(prob, self.size, beta)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "priorities": self.priorities.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        super().load_state_dict(sd)
        if "priorities" in sd:
            self.priorities.load_state_dict(sd["priorities"])


def make_replay(
    n: int, train, obs_dim: int, n_actions: int, *, store_mask: bool, store_done: bool = False
):
    """The replay a run's settings ask for: uniform, or prioritised (``prioritized``);
    ``store_done`` keeps episode ends for n-step returns."""
    kw = {"store_mask": store_mask, "store_done": store_done}
    if train.prioritized:
        return PrioritizedReplay(
            n, train.buffer_size, obs_dim, n_actions, alpha=train.per_alpha, **kw
        )
    return StackedReplay(n, train.buffer_size, obs_dim, n_actions, **kw)
