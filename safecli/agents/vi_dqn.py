"""VI-DQN: DQN masked by the value-iteration safety mask of a domain's model.

The mask is the same for every seed: it comes from the ground truth
(`safecli.groundtruth`), queried with the simulator's own state.

In the paper's terms: P_VI(s, a) is the value-iteration solution of the safety MDP, the
safe set ``A_θ(s) = {a : P_VI(s, a) ≥ θ}`` (argmax_a P_VI where empty), and the loss is
`MaskedDQN`'s (`safecli.agents.dqn`, autograd reference and test there)::

    L_Q = mean ℓ(Q(s,a) − [r + γ (1 − done) max_{a' ∈ A(s')} Q̄(s', a')])

with ``A(s') = A_θ(s')`` under mask_bellman, every action otherwise. Nothing is learned
about safety: only Q trains.
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.dqn import MaskedDQN


class VIDQN(MaskedDQN):
    name = "vi-dqn"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.mask_source is None:
            raise ValueError(f"vi-dqn needs a ground-truth model of {self.domain.name}")

    def p_safe(self, obs: torch.Tensor, state: dict, models: slice | None = None):
        # One model for all seeds: the rows of ``state`` are the seeds (training) or the
        # episodes of one seed (evaluation); either way the result is [N or 1, B, A].
        p = np.asarray(self.mask_source.p_safe(state), dtype=np.float64)
        n_models, batch = obs.shape[0], obs.shape[1]
        return p.reshape(n_models, batch, -1)
