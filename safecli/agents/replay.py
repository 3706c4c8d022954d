"""A replay buffer per seed, stored stacked: one ``[N, capacity, F]`` float tensor.

All seeds step in lockstep (one env each), so they share the write pointer; each seed
samples its own minibatch indices from its own generator. A transition's fields sit side
by side in one row (``COLUMNS``), so storing is one write and sampling one
``index_select``: per-call overhead, not bytes, is what a small-network step pays for.
Actions are stored as floats (exact for any action count below 2²⁴).
"""

from __future__ import annotations

import numpy as np
import torch


class StackedReplay:
    def __init__(
        self,
        n: int,
        capacity: int,
        obs_dim: int,
        n_actions: int,
        *,
        store_mask: bool,
        store_done: bool = False,
    ):
        self.n, self.capacity, self.obs_dim = n, capacity, obs_dim
        d = obs_dim
        # Column ranges of each field in a row.
        self.columns = {
            "obs": slice(0, d),
            "next_obs": slice(d, 2 * d),
            "actions": slice(2 * d, 2 * d + 1),
            "rewards": slice(2 * d + 1, 2 * d + 2),
            "safe_rewards": slice(2 * d + 2, 2 * d + 3),  # 1 on reaching a goal, else 0
            "terminals": slice(2 * d + 3, 2 * d + 4),  # 1 at goal/unsafe; 0 at time-limit cuts
        }
        self._split = (d, d, 4)  # `gather`'s one split of a row, in ``columns``' order
        self.data = torch.zeros(n, capacity, 2 * d + 4)
        self._row = np.zeros((n, 2 * d + 4), dtype=np.float32)
        self._row_t = torch.from_numpy(self._row)  # shares ``_row``'s memory
        # The next state's allowed actions, for a mask-restricted Bellman target (optional).
        self.next_allowed = (
            torch.ones(n, capacity, n_actions, dtype=torch.bool) if store_mask else None
        )
        # Where an episode ended (terminal or time-limit cut), for n-step returns (optional).
        self.dones = torch.zeros(n, capacity, dtype=torch.bool) if store_done else None
        self.ptr = 0
        self.size = 0
        self._offsets = torch.arange(n)[:, None] * capacity

    def field(self, name: str) -> torch.Tensor:
        """A view ``[N, capacity, …]`` of one field (obs/next_obs keep their last axis)."""
        view = self.data[..., self.columns[name]]
        return view if name in ("obs", "next_obs") else view[..., 0]

    def add(
        self, obs, actions, rewards, safe_rewards, terminals, next_obs, next_allowed=None, done=None
    ):
        """Append one transition per seed (arrays with leading dim N)."""
        # One float32 row per seed, assembled in a buffer kept for it (each field cast to
        # float32 as np.concatenate/astype did) and copied into the slot in one call.
        row, d = self._row, self.obs_dim
        row[:, :d] = np.asarray(obs).reshape(self.n, -1)
        row[:, d : 2 * d] = np.asarray(next_obs).reshape(self.n, -1)
        row[:, 2 * d] = actions
        row[:, 2 * d + 1] = rewards
        row[:, 2 * d + 2] = safe_rewards
        row[:, 2 * d + 3] = terminals
        self.data.select(1, self.ptr).copy_(self._row_t)
        if self.next_allowed is not None and next_allowed is not None:
            self.next_allowed[:, self.ptr] = torch.as_tensor(next_allowed)
        if self.dones is not None:
            self.dones[:, self.ptr] = torch.as_tensor(np.asarray(done, dtype=bool))
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, rngs: list[np.random.Generator], batch_size: int) -> torch.Tensor:
        # Each seed's own draw, as before; filling one array skips ``np.stack``'s Python.
        idx = np.empty((len(rngs), batch_size), dtype=np.int64)
        for i, rng in enumerate(rngs):
            idx[i] = rng.integers(0, self.size, batch_size)
        return torch.from_numpy(idx)

    def gather(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """The rows ``idx[N, B]`` of each seed's buffer, split into named fields."""
        n, b = idx.shape
        flat = (idx + self._offsets).reshape(-1)
        rows = self.data.view(n * self.capacity, -1).index_select(0, flat).view(n, b, -1)
        # The fields as views, two calls: obs | next_obs | the four scalar columns.
        obs, next_obs, scalars = rows.split(self._split, dim=-1)
        actions, rewards, safe_rewards, terminals = scalars.unbind(-1)
        batch = {
            "obs": obs,
            "next_obs": next_obs,
            "actions": actions.long(),
            "rewards": rewards,
            "safe_rewards": safe_rewards,
            "terminals": terminals,
            "index": idx,  # where they came from (n-step returns read the rows after)
        }
        if self.next_allowed is not None:
            masks = self.next_allowed.view(n * self.capacity, -1).index_select(0, flat)
            batch["next_allowed"] = masks.view(n, b, -1)
        return batch

    # ---- checkpoints: everything is a tensor or an int (safe for weights_only loads) ----
    def state_dict(self) -> dict:
        sd = {"data": self.data, "ptr": self.ptr, "size": self.size}
        if self.next_allowed is not None:
            sd["next_allowed"] = self.next_allowed
        if self.dones is not None:
            sd["dones"] = self.dones
        return sd

    def load_state_dict(self, sd: dict) -> None:
        self.data.copy_(sd["data"])
        if self.next_allowed is not None and "next_allowed" in sd:
            self.next_allowed.copy_(sd["next_allowed"])
        if self.dones is not None and "dones" in sd:
            self.dones.copy_(sd["dones"])
        self.ptr, self.size = int(sd["ptr"]), int(sd["size"])
