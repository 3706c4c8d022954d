"""The deployed policy of one run, as the diagnostics use it.

`PolicyView` adapts a kept policy (`safecli.runner.policies.Policy`, loaded from the
run's results folder) to what the diagnostics ask: the mask's P_safe (None for an
unmasked policy), the deployed action with its mask statistics, and the safest action
``argmax_a P_safe`` that Monte-Carlo rollouts follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safecli.runner.policies import Policy


@dataclass
class PolicyView:
    policy: Policy

    @property
    def theta(self) -> float | None:
        return self.policy.theta

    @property
    def masked(self) -> bool:
        return self.policy.masked

    @property
    def learned_mask(self) -> bool:
        """P_safe comes from a network of this run (Two-DQN, Joint-DQN), not from VI."""
        return self.policy.mask == "network"

    def p_safe(self, obs: np.ndarray, state: dict) -> np.ndarray | None:
        """float[B, A]: the mask's P_safe; None for an unmasked policy."""
        if not self.masked:
            return None
        return np.asarray(self.policy.p_safe(obs, state), dtype=np.float64)

    def act(self, obs: np.ndarray, state: dict) -> tuple[np.ndarray, dict]:
        """The deployed action (greedy Q among the allowed actions) and its mask info."""
        return self.policy(obs, state)

    def safest(self, obs: np.ndarray, state: dict) -> np.ndarray:
        """int[B]: ``argmax_a P_safe``; the deployed action where there is no mask."""
        p = self.p_safe(obs, state)
        return self.act(obs, state)[0] if p is None else p.argmax(-1)
