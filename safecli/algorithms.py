"""The table of algorithms: one row each, and everything else reads it.

Config validation and run hashes (`knobs`), the CLI's lists and pair checks (`applies_to`,
`description`), the runner (`trainer_cls`, `needs_model` for its mask source), Table 1's
columns (`table_order`) and the figures' legends (`label`, `colour`, `plot_order`) all
come from here. A new algorithm is one module (its trainer) plus one row.

This module imports no learner: the trainer is named by ``"module:Class"`` and imported on
first use (as domains name their simulators), so reports and config stay below agents.
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass

_SAFETY = ("anneal_gamma_safe", "gamma_safe_fraction", "sigmoid")
_P_SAFE = (
    "mask_bellman",
    "safety_loss",
    "safety_horizon",
    "safety_double_q",
    "mask_rule",
    "safety_n_step",
    "safety_n_step_after_goals",
)


# Evaluation-only knobs of the masked algorithms: a second final evaluation under another
# mask rule (phase "final_rule"); they enter the hash, never the training.
_DEPLOY = ("deploy_rule", "deploy_theta")

# Two-DQN's stage-1 knobs and its mask rule (the deploy shield reads the same ones).
_STAGE1 = (
    "safety_eps_end",
    "safety_eps_fraction",
    *_SAFETY,
    "stage1_steps",
    "safety_loss",
    "stage1_behaviour",
    "stage1_theta",
    "safety_horizon",
    "safety_double_q",
    "mask_rule",
    "safety_n_step",
    "safety_n_step_after_goals",
    "stage1_best_mask",
)


# MaskablePPO's knobs (the PPO rows; defaults and why in safecli/config.py).
_PPO = ("ppo_n_steps", "ppo_batch_size", "ppo_n_epochs", "ppo_lr")


@dataclass(frozen=True)
class AlgorithmSpec:
    name: str  # CLI name, e.g. "two-dqn"
    trainer_path: str  # "module:Class" of its trainer (the runner's `Trainer` contract)
    label: str  # figure legends, index.html
    colour: str  # matplotlib colour of its curves
    table_order: int  # Table 1 column order
    plot_order: int  # legend order (the baselines first)
    masked: bool  # takes a θ: its deployed policy is masked by P_safe ≥ θ
    knobs: tuple[str, ...]  # the AlgoSettings fields it reads: only these enter its hash
    needs_model: bool = False  # trains against the domain's value-iteration model
    domains: tuple[str, ...] | None = None  # the domains it applies to (None: any)
    # Its stage 1 ignores θ: learned once per (domain, settings, seeds), shared by every θ
    # (safecli/runner/stage1.py).
    shares_stage1: bool = False
    # Its knob layers start from another algorithm's (the deploy shield's stage 1 *is*
    # Two-DQN's, so it reads [algos.two-dqn] first, then its own tables).
    layers_from: str | None = None
    # A column of Table 1 (a competitor); False: shown in a note beside it (tabular-safety
    # checks Theorem 1 on Sub Hunt, it is not a deep-RL competitor).
    in_table1: bool = True
    description: str = ""
    # Modules of optional dependencies its trainer imports (sb3_contrib for the PPO rows).
    requires: tuple[str, ...] = ()
    # Left out of ``--algo all`` (run, sweep): named explicitly, as highway is for domains
    # (the PPO rows: an optional library, one model per seed, rollouts that must divide the
    # checkpoint interval).
    opt_in: bool = False

    @property
    def trainer_cls(self) -> type:
        module, _, name = self.trainer_path.partition(":")
        return getattr(importlib.import_module(module), name)

    def installed(self) -> bool:
        """Its trainer's module and the optional dependencies it needs exist in this install."""
        modules = (self.trainer_path.partition(":")[0], *self.requires)
        return all(importlib.util.find_spec(m) is not None for m in modules)

    def applies_to(self, env: str) -> bool:
        """Can it run on domain ``env`` here (its domain list, its model, its module)?"""
        if self.domains is not None and env not in self.domains:
            return False
        if self.needs_model:
            from safecli.groundtruth import has_ground_truth

            if not has_ground_truth(env):
                return False
        return self.installed()


ALGORITHMS: dict[str, AlgorithmSpec] = {
    spec.name: spec
    for spec in [
        AlgorithmSpec(
            name="dqn",
            trainer_path="safecli.agents.dqn:DQN",
            label="DQN",
            colour="tab:gray",
            table_order=0,
            plot_order=0,
            masked=False,
            knobs=(),
            description="standard DQN (no mask)",
        ),
        AlgorithmSpec(
            name="two-dqn",
            trainer_path="safecli.agents.two_stage:TwoDQN",
            label="Two-DQN",
            colour="tab:blue",
            table_order=1,
            plot_order=2,
            masked=True,
            knobs=(*_STAGE1, "mask_bellman", *_DEPLOY),
            shares_stage1=True,
            description="Two-DQN: learn P_safe (stage 1), then DQN masked by it (stage 2)",
        ),
        AlgorithmSpec(
            name="joint-dqn",
            trainer_path="safecli.agents.joint:JointDQN",
            label="Joint-DQN",
            colour="tab:green",
            table_order=2,
            plot_order=3,
            masked=True,
            knobs=(
                *_SAFETY,
                "lambda_safe",
                "beta_fraction",
                "mask_after_goals",
                *_P_SAFE,
                *_DEPLOY,
            ),
            description="Joint-DQN: P_safe and Q learned together, β-decayed masking",
        ),
        AlgorithmSpec(
            name="vi-dqn",
            trainer_path="safecli.agents.vi_dqn:VIDQN",
            label="VI-DQN",
            colour="tab:orange",
            table_order=3,
            plot_order=1,
            masked=True,
            knobs=("mask_bellman", "mask_rule", *_DEPLOY),
            needs_model=True,
            description="shielded DQN with the VI model: masked by the value-iteration P_safe",
        ),
        AlgorithmSpec(
            name="tabular-safety",
            trainer_path="safecli.agents.tabular_trainer:TabularSafetyTrainer",
            label="tabular P_safe",
            colour="tab:purple",
            table_order=4,
            plot_order=4,
            masked=False,
            knobs=("omega", "n_envs"),
            needs_model=True,  # the exact P_safe, to measure the table's error
            domains=("subhunt",),
            in_table1=False,
            description="tabular Q-learning of P_safe on the safety MDP (Sub Hunt, Theorem 1)",
        ),
        # Issue 20's benchmark baselines (docs/BENCHMARK_METHODS.md).
        AlgorithmSpec(
            name="penalty-dqn",
            trainer_path="safecli.agents.penalty:PenaltyDQN",
            label="Penalty DQN",
            colour="tab:brown",
            table_order=5,
            plot_order=5,
            masked=False,
            knobs=("penalty",),
            description="Penalty DQN: DQN on the reward minus `penalty` at an unsafe outcome",
        ),
        AlgorithmSpec(
            name="lagrangian-dqn",
            trainer_path="safecli.agents.lagrangian:LagrangianDQN",
            label="Lagrangian DQN",
            colour="tab:red",
            table_order=6,
            plot_order=6,
            masked=False,
            knobs=("budget", "lagrange_lr"),
            description="Lagrangian DQN: cost critic, act on Q_r − λQ_c, λ by dual ascent "
            "on P(unsafe) − `budget`",
        ),
        AlgorithmSpec(
            name="deploy-shield",
            trainer_path="safecli.agents.deploy_shield:DeployShieldDQN",
            label="DQN + deploy shield",
            colour="tab:cyan",
            table_order=7,
            plot_order=7,
            masked=True,
            knobs=_STAGE1,  # Two-DQN's stage 1 and the mask rule used at test; no masked target
            shares_stage1=True,
            layers_from="two-dqn",
            description="DQN trained unmasked, Two-DQN's learned mask applied at test time only",
        ),
        # sb3-contrib's MaskablePPO through SafetyMaskWrapper (docs/BENCHMARK_METHODS.md);
        # `pip install safecli[ppo]`.
        AlgorithmSpec(
            name="ppo",
            trainer_path="safecli.agents.ppo:MaskablePPOTrainer",
            label="PPO",
            colour="tab:olive",
            table_order=8,
            plot_order=8,
            masked=False,
            knobs=_PPO,
            requires=("sb3_contrib",),
            opt_in=True,
            description="PPO (sb3-contrib's MaskablePPO, every action allowed)",
        ),
        AlgorithmSpec(
            name="ppo-vi-shield",
            trainer_path="safecli.agents.ppo:MaskablePPOVIShield",
            label="PPO + VI shield",
            colour="tab:pink",
            table_order=9,
            plot_order=9,
            masked=True,
            knobs=(*_PPO, *_DEPLOY),
            needs_model=True,
            requires=("sb3_contrib",),
            opt_in=True,
            description="MaskablePPO masked by the value-iteration P_safe ≥ θ",
        ),
        AlgorithmSpec(
            name="ppo-learned-shield",
            trainer_path="safecli.agents.ppo:MaskablePPOLearnedShield",
            label="PPO + learned shield",
            colour="darkslateblue",
            table_order=10,
            plot_order=10,
            masked=True,
            # Two-DQN's stage 1 (its mask rule aside: PPO masks by the absolute θ only).
            knobs=(*(k for k in _STAGE1 if k != "mask_rule"), *_PPO, *_DEPLOY),
            shares_stage1=True,
            layers_from="two-dqn",
            requires=("sb3_contrib",),
            opt_in=True,
            description="Two-DQN's stage 1 learns P_safe, then MaskablePPO masked by it",
        ),
    ]
}


class UnknownAlgorithmError(KeyError):
    pass


def get_algorithm(name: str) -> AlgorithmSpec:
    try:
        return ALGORITHMS[name]
    except KeyError:
        known = ", ".join(ALGORITHMS)
        raise UnknownAlgorithmError(f"unknown algorithm {name!r} (known: {known})") from None


def algorithm_names() -> tuple[str, ...]:
    return tuple(ALGORITHMS)


def masked_algorithms() -> tuple[str, ...]:
    return tuple(a for a, s in ALGORITHMS.items() if s.masked)


def staged_algorithms() -> tuple[str, ...]:
    """Algorithms whose first stage is Two-DQN's shared stage 1."""
    return tuple(a for a, s in ALGORITHMS.items() if s.shares_stage1)


def layers_from(name: str) -> str | None:
    spec = ALGORITHMS.get(name)
    return spec.layers_from if spec else None


def algo_fields() -> dict[str, tuple[str, ...]]:
    """Each algorithm's knobs (the AlgoSettings fields it reads)."""
    return {a: s.knobs for a, s in ALGORITHMS.items()}


def table_key(name: str) -> tuple[int, int]:
    """Sort key of Table 1's columns: the rows' order, then algorithms the table does not
    know (stored runs of a removed one) after them, so none vanishes from a table."""
    spec = ALGORITHMS.get(name)
    return (0, spec.table_order) if spec else (1, 0)


def plot_key(name: str) -> tuple[int, int]:
    """Sort key of the figures' legends (the same rule, in legend order)."""
    spec = ALGORITHMS.get(name)
    return (0, spec.plot_order) if spec else (1, 0)


def in_table1(name: str) -> bool:
    """Is ``name`` a column of Table 1 (unknown names are: nothing vanishes)?"""
    spec = ALGORITHMS.get(name)
    return spec.in_table1 if spec else True


def table_order(names) -> list[str]:
    """``names`` (each once) in Table 1's column order."""
    return sorted(dict.fromkeys(names), key=table_key)


def label(name: str) -> str:
    spec = ALGORITHMS.get(name)
    return spec.label if spec else name


def colour(name: str, default: str = "black") -> str:
    spec = ALGORITHMS.get(name)
    return spec.colour if spec else default
