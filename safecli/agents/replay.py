"""A replay buffer per seed, stored stacked: ``[N, capacity, …]`` tensors.

All seeds step in lockstep (one env each), so they share the write pointer; each seed
samples its own minibatch indices from its own generator.
"""

from __future__ import annotations

import numpy as np
import torch


class StackedReplay:
    def __init__(self, n: int, capacity: int, obs_dim: int, n_actions: int, *, store_mask: bool):
        self.n, self.capacity = n, capacity
        self.obs = torch.zeros(n, capacity, obs_dim)
        self.next_obs = torch.zeros(n, capacity, obs_dim)
        self.actions = torch.zeros(n, capacity, dtype=torch.int64)
        self.rewards = torch.zeros(n, capacity)
        self.safe_rewards = torch.zeros(n, capacity)  # 1 on reaching a goal, else 0
        self.terminals = torch.zeros(n, capacity)  # 1 at goal/unsafe; 0 at time-limit cuts
        # The next state's allowed actions, for a mask-restricted Bellman target (optional).
        self.next_allowed = (
            torch.ones(n, capacity, n_actions, dtype=torch.bool) if store_mask else None
        )
        self.ptr = 0
        self.size = 0
        self._offsets = torch.arange(n)[:, None] * capacity

    def add(self, obs, actions, rewards, safe_rewards, terminals, next_obs, next_allowed=None):
        """Append one transition per seed (arrays with leading dim N)."""
        i = self.ptr
        self.obs[:, i] = torch.as_tensor(obs)
        self.next_obs[:, i] = torch.as_tensor(next_obs)
        self.actions[:, i] = torch.as_tensor(actions)
        self.rewards[:, i] = torch.as_tensor(rewards, dtype=torch.float32)
        self.safe_rewards[:, i] = torch.as_tensor(safe_rewards, dtype=torch.float32)
        self.terminals[:, i] = torch.as_tensor(terminals, dtype=torch.float32)
        if self.next_allowed is not None and next_allowed is not None:
            self.next_allowed[:, i] = torch.as_tensor(next_allowed)
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, rngs: list[np.random.Generator], batch_size: int) -> torch.Tensor:
        idx = np.stack([rng.integers(0, self.size, batch_size) for rng in rngs])
        return torch.from_numpy(idx)

    def gather(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        # One flat index_select per field is much cheaper than 2-D fancy indexing.
        n, b = idx.shape
        flat = (idx + self._offsets).reshape(-1)

        def take(t: torch.Tensor) -> torch.Tensor:
            return (
                t.reshape(n * self.capacity, *t.shape[2:])
                .index_select(0, flat)
                .reshape(n, b, *t.shape[2:])
            )

        batch = {
            "obs": take(self.obs),
            "next_obs": take(self.next_obs),
            "actions": take(self.actions),
            "rewards": take(self.rewards),
            "safe_rewards": take(self.safe_rewards),
            "terminals": take(self.terminals),
        }
        if self.next_allowed is not None:
            batch["next_allowed"] = take(self.next_allowed)
        return batch

    # ---- checkpoints: everything is a tensor or an int (safe for weights_only loads) ----
    def state_dict(self) -> dict:
        sd = {
            "obs": self.obs,
            "next_obs": self.next_obs,
            "actions": self.actions,
            "rewards": self.rewards,
            "safe_rewards": self.safe_rewards,
            "terminals": self.terminals,
            "ptr": self.ptr,
            "size": self.size,
        }
        if self.next_allowed is not None:
            sd["next_allowed"] = self.next_allowed
        return sd

    def load_state_dict(self, sd: dict) -> None:
        for k in ("obs", "next_obs", "actions", "rewards", "safe_rewards", "terminals"):
            getattr(self, k).copy_(sd[k])
        if self.next_allowed is not None and "next_allowed" in sd:
            self.next_allowed.copy_(sd["next_allowed"])
        self.ptr, self.size = int(sd["ptr"]), int(sd["size"])
