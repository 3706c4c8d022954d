"""Algorithm names on the command line → trainer classes."""

from __future__ import annotations

from safecli.agents.dqn import DQN
from safecli.agents.joint import JointDQN
from safecli.agents.tabular_trainer import TabularSafetyTrainer
from safecli.agents.two_stage import TwoDQN
from safecli.agents.vi_dqn import VIDQN

TRAINERS = {
    "dqn": DQN,
    "two-dqn": TwoDQN,
    "joint-dqn": JointDQN,
    "vi-dqn": VIDQN,
    "tabular-safety": TabularSafetyTrainer,
}

ALGO_INFO = {
    "dqn": "standard DQN (no mask)",
    "two-dqn": "Two-DQN: learn P_safe (stage 1), then DQN masked by it (stage 2)",
    "joint-dqn": "Joint-DQN: P_safe and Q learned together, β-decayed masking",
    "vi-dqn": "DQN masked by the value-iteration P_safe of the domain's model",
    "tabular-safety": "tabular Q-learning of P_safe on the safety MDP (Sub Hunt, Theorem 1)",
}
