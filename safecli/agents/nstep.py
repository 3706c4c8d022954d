"""n-step returns read from the replay at sampling time (Sutton 1988; Rainbow's n-step).

A sampled transition ``t`` becomes ``(s_t, a_t, Σ_{k<m} γ^k r_{t+k}, s_{t+m})`` with
``m ≤ n`` steps: fewer where the episode ended (a goal, an unsafe state or a time-limit
cut) or where the buffer holds nothing newer yet. The bootstrap discount is then
``γ^m`` per sample, and the target bootstraps from the m-th transition's next state
exactly as the one-step target does (not at a terminal, yes at a time-limit cut).

Computed when sampling, not when storing, so γ may change during training (Two-DQN's
γ_safe rises to 1) and each learner may use its own n. Each seed reads only its own
buffer row, so seed batching stays exact. ``n = 1`` returns the batch untouched.

Uncorrected, as in Rainbow (no importance weights): off-policy, the target values the
behaviour's own next ``m - 1`` actions, not the greedy ones. For P_safe (``safety_n_step``)
that errs low, since no behaviour reaches the goal more safely than the safest policy: a
pessimistic mask, the direction in which the VI mask's noisier model errs too. The learned
P_safe is then no longer Theorem 1's fixed point but that of "behave for m − 1 steps, then
act greedily on P_safe" (it is what brought Urban's Joint-DQN and Navigation's Two-DQN
below DQN in the design of the ``strong`` preset; docs/DESIGN_NOTES.md).
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.replay import StackedReplay


def _at(replay: StackedReplay, key: str, rows: torch.Tensor) -> torch.Tensor:
    """``[N, B]`` of one scalar field at buffer rows ``rows[N, B]`` (``"costs"`` is
    derived: 1 exactly at an unsafe outcome, a terminal that is not a goal)."""
    if key == "costs":
        return _at(replay, "terminals", rows) - _at(replay, "safe_rewards", rows)
    return replay.field(key).gather(1, rows)


def n_step_view(
    replay: StackedReplay,
    batch: dict[str, torch.Tensor],
    keys: tuple[str, ...],
    gamma: float,
    n: int | np.ndarray,
) -> tuple[dict[str, torch.Tensor], float | torch.Tensor]:
    """The batch with each reward field in ``keys`` summed over up to ``n`` steps, the
    next state/terminal/next-state mask of the last of them, and the discount ``γ^m``
    (``[N, B]``) to pass as the learner's γ. ``n`` is one for all seeds or one per seed
    (``[N]``: a seed at 1 gets its one-step transition, with γ as a per-sample tensor)."""
    per_seed = None
    if isinstance(n, np.ndarray):
        if (n == n[0]).all():
            n = int(n[0])
        else:
            per_seed = torch.from_numpy(n.astype(np.int64))[:, None]
            n = int(n.max())
    if n == 1:
        return batch, gamma
    if replay.dones is None:
        raise ValueError("n-step returns need a replay that stores episode ends")
    idx = batch["index"]
    cap = replay.capacity
    newer = (replay.ptr - 1 - idx) % cap  # transitions stored after idx (same episode or not)
    alive = torch.ones_like(idx, dtype=torch.bool)
    disc = torch.ones(idx.shape, dtype=torch.float32)
    sums = {k: torch.zeros(idx.shape, dtype=torch.float32) for k in keys}
    last = idx
    for k in range(n):
        rows = (idx + k) % cap
        if k:
            alive = alive & (newer >= k) & ~replay.dones.gather(1, (idx + k - 1) % cap)
            if per_seed is not None:
                alive = alive & (per_seed > k)
        for key in keys:
            sums[key] += torch.where(alive, disc * _at(replay, key, rows), 0.0)
        last = torch.where(alive, rows, last)
        disc = torch.where(alive, disc * gamma, disc)
    out = dict(batch)
    out.update(sums)
    out["terminals"] = _at(replay, "terminals", last)
    d = replay.obs_dim
    flat = (last + torch.arange(idx.shape[0])[:, None] * cap).reshape(-1)
    rows = replay.data.view(-1, replay.data.shape[-1]).index_select(0, flat)
    out["next_obs"] = rows[:, replay.columns["next_obs"]].view(*idx.shape, d)
    if "next_allowed" in batch:
        masks = replay.next_allowed.view(-1, replay.next_allowed.shape[-1]).index_select(0, flat)
        out["next_allowed"] = masks.view(*idx.shape, -1)
    return out, disc
