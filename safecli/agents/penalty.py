"""Penalty DQN: DQN on the reward minus ``penalty`` at every unsafe outcome.

The usual first answer to "make DQN safe": fold the constraint into the reward. The
penalty is in the domain's own reward units (before ``reward_scale``); reported returns
stay the true, unpenalised ones, so a penalty buys safety at a visible price. With
``penalty = 0`` this is DQN bit for bit.
"""

from __future__ import annotations

import numpy as np

from safecli.agents.dqn import DQN
from safecli.domains.base import UNSAFE


class PenaltyDQN(DQN):
    name = "penalty-dqn"

    def learning_reward(self, result) -> np.ndarray:
        # In the reward's own dtype, so penalty 0 rounds exactly like DQN.
        unsafe = (result.outcome == UNSAFE).astype(result.reward.dtype)
        return (result.reward - self.algo.penalty * unsafe) * self.hp.reward_scale
