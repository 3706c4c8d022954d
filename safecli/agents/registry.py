"""Algorithm names on the command line → trainer classes."""

from __future__ import annotations

from safecli.agents.deploy_shield import DeployShieldDQN
from safecli.agents.dqn import DQN
from safecli.agents.joint import JointDQN
from safecli.agents.lagrangian import LagrangianDQN
from safecli.agents.penalty import PenaltyDQN
from safecli.agents.tabular_trainer import TabularSafetyTrainer
from safecli.agents.two_stage import TwoDQN
from safecli.agents.vi_dqn import VIDQN

TRAINERS = {
    "dqn": DQN,
    "two-dqn": TwoDQN,
    "joint-dqn": JointDQN,
    "vi-dqn": VIDQN,
    "tabular-safety": TabularSafetyTrainer,
    # issue 20's benchmark baselines
    "penalty-dqn": PenaltyDQN,
    "lagrangian-dqn": LagrangianDQN,
    "deploy-shield": DeployShieldDQN,
}

ALGO_INFO = {
    "dqn": "standard DQN (no mask)",
    "two-dqn": "Two-DQN: learn P_safe (stage 1), then DQN masked by it (stage 2)",
    "joint-dqn": "Joint-DQN: P_safe and Q learned together, β-decayed masking",
    "vi-dqn": "shielded DQN with the VI model: masked by the value-iteration P_safe",
    "tabular-safety": "tabular Q-learning of P_safe on the safety MDP (Sub Hunt, Theorem 1)",
    "penalty-dqn": "Penalty DQN: DQN on the reward minus `penalty` at an unsafe outcome",
    "lagrangian-dqn": "Lagrangian DQN: cost critic, act on Q_r − λQ_c, λ by dual ascent "
    "on P(unsafe) − `budget`",
    "deploy-shield": "DQN trained unmasked, Two-DQN's learned mask applied at test time only",
}
