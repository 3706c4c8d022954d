"""The table of algorithms: one row each, its settings beside it, and everything else
reads it.

An algorithm's knobs come in blocks (the P_safe learner, Two-DQN's stage 1, the deploy
rule, …), each a frozen dataclass declared once here with every field's bound
(safecli.core.bounds); a row names the blocks it reads, and only their fields enter its config
hash. `safecli.config.AlgoSettings`, the stored and hashed record, is all blocks together.

Config validation and run hashes (`knobs`), the CLI's lists and pair checks (`applies_to`,
`description`), the runner (`trainer_cls`, `mask_source`, `learns_network`), Table 1's
columns (`table_order`, `in_table1`), the θ sweep (`theta_sweep`), the paper's checks
(`in_paper`, `reference`) and the figures' legends (`label`, `colour`, `plot_order`) all
come from here: a question about an algorithm is asked of its row, never of its name.
A new algorithm is one module (its trainer) plus one row.

This module stands on the ground floor: it imports no other safecli module but the bound
declarations (`safecli.core.bounds`, which import nothing). The trainer is named by
``"module:Class"`` and imported on first use (as domains name their simulators), so
reports and config stay below agents.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
from dataclasses import dataclass

from safecli.core.bounds import MAX_STEPS, THETA, UNIT, setting

SAFETY_LOSSES = ("squared", "cross-entropy")
STAGE1_BEHAVIOURS = ("greedy-p", "allowed-progress", "allowed-uniform", "allowed-reward")
SAFETY_HORIZONS = ("eventually", "within")
MASK_RULES = ("absolute", "relative")  # training's; deployment adds "budget"
DEPLOY_RULES = (*MASK_RULES, "budget")  # at deployment; "budget" is `agents.mask_rules.RiskBudget`
LATER_THETA = dataclasses.replace(THETA, later=True)


# ---- the knob blocks (each default is the paper's behaviour) ---------------------------------
@dataclass(frozen=True)
class PSafeLearner:
    """The learned P_safe network: its output, its γ_safe schedule, its loss and targets."""

    anneal_gamma_safe: bool = True
    # share of the budget over which γ_safe rises to 1
    gamma_safe_fraction: float = setting(1.0, bound=UNIT)
    sigmoid: bool = True
    # The P_safe learner's loss: "squared" (the paper's; Huber, which equals half the
    # squared error for P's errors in [-1, 1]) or "cross-entropy" (against the bootstrapped
    # target; its gradient does not vanish as the sigmoid saturates near 0 or 1).
    safety_loss: str = setting("squared", choices=SAFETY_LOSSES, later=True)
    # P_safe's meaning: "eventually" reach the goal (the paper), or reach it "within" the
    # episode's remaining horizon (time remaining as an extra input; a time-limit cut is a
    # failure for P_safe, not bootstrapped).
    safety_horizon: str = setting("eventually", choices=SAFETY_HORIZONS, later=True)
    # P_safe target P_target(s', argmax_a' P_online(s', a'))
    safety_double_q: bool = setting(False, later=True)
    # The P_safe learner's n-step returns (1: the paper's). Uncorrected off-policy n-step
    # targets value the behaviour's next n - 1 actions, so P_safe errs low: a more cautious
    # mask (agents/nstep.py).
    safety_n_step: int = setting(1, ge=1, le=1000, later=True)
    # Per seed, P_safe keeps one-step targets until that seed's training has reached the
    # goal this many times, then takes `safety_n_step` (0: n-step from the first update).
    # Why: n-step targets pull P_safe down before any goal is seen, and a mask that is
    # closed everywhere may never let the behaviour find the goal (Navigation).
    safety_n_step_after_goals: int = setting(0, ge=0, le=MAX_STEPS, later=True)


@dataclass(frozen=True)
class MaskRule:
    """Which actions a P_safe mask allows while training."""

    # "absolute" P ≥ θ (paper, argmax fallback) or "relative" P ≥ θ·max P.
    mask_rule: str = setting("absolute", choices=MASK_RULES, later=True)


@dataclass(frozen=True)
class MaskedTarget:
    """The reward learner's TD target under the mask."""

    mask_bellman: bool = False  # bootstrap over the allowed next actions only


@dataclass(frozen=True)
class Stage1:
    """Two-DQN's first stage: learning P_safe alone, shared by every θ of its stage 2."""

    safety_eps_end: float = setting(0.05, bound=UNIT)
    safety_eps_fraction: float = setting(0.5, bound=UNIT)
    stage1_steps: int = setting(0, ge=0, le=MAX_STEPS)  # 0: the domain's train_steps
    # Stage 1's behaviour policy: "greedy-p" (ε-greedy on P_safe, the paper's reading),
    # "allowed-progress" (ε-greedy with the domain's most progressive action the current
    # mask allows at `stage1_theta`), "allowed-uniform" (a uniform allowed action),
    # "allowed-reward" (ε-greedy on a reward Q trained in stage 1 only, among the allowed
    # actions, or all of them where none is allowed; see agents/behaviour.py).
    stage1_behaviour: str = setting("greedy-p", choices=STAGE1_BEHAVIOURS, later=True)
    stage1_theta: float = setting(0.99, bound=LATER_THETA)  # fixed: stage 1 ignores θ
    # Freeze, for stage 2, the P_safe of the stage-1 checkpoint whose evaluation (argmax
    # P_safe on its own episodes) reached the goal most often, a later one winning ties,
    # instead of stage 1's last iterate. Why: on Navigation the last stage-1 update can
    # break a mask that was right for 35 k steps.
    stage1_best_mask: bool = setting(False, later=True)


@dataclass(frozen=True)
class JointSchedule:
    """Joint-DQN: P_safe and Q learned together, the mask phased in by β."""

    lambda_safe: float = setting(1.0, ge=0.0)  # λ of eq. 6: weight of the P_safe TD loss
    beta_fraction: float = setting(0.5, bound=UNIT)
    # What "with probability β" does, two readings of the paper: "candidates" (§5.2: the
    # candidate set is the whole action space, then ε-greedy on Q among it) or "uniform"
    # (Algorithm 4: an action drawn uniformly from the whole action space).
    beta_action: str = setting("candidates", choices=("candidates", "uniform"), later=True)
    # Per seed, act without the mask (as with β = 1) until that seed's training has reached
    # the goal this many times (0: the paper's β schedule alone). Why: before the first
    # goal every P_safe target is 0, so once β has decayed a seed that has not found the
    # goal is held to argmax P_safe and may never find it (on Navigation 5 of seeds 43-59
    # never reached it, one ending 100 % unsafe).
    mask_after_goals: int = setting(0, ge=0, le=MAX_STEPS, later=True)


@dataclass(frozen=True)
class DeployRule:
    """A second final evaluation of the last iterate under another mask rule (phase
    "final_rule", on the same episodes as "final"; Table 1 with `--deploy rule`), and with
    `deploy_best` of the best checkpoint too ("final_best_rule"). Training never reads it."""

    # "" = none; else one of DEPLOY_RULES, such as "budget" (a risk budget per episode),
    # at `deploy_theta` (None: the run's θ).
    deploy_rule: str = setting("", choices=("", *DEPLOY_RULES), later=True)
    deploy_theta: float | None = setting(None, bound=LATER_THETA)


@dataclass(frozen=True)
class TabularSafety:
    """Tabular Q-learning of P_safe on the safety MDP (Sub Hunt)."""

    omega: float = setting(0.6, gt=0.5, le=1.0)  # Robbins–Monro step-size exponent
    n_envs: int = setting(64, ge=1, le=4096)  # Sub Hunt copies stepped together


@dataclass(frozen=True)
class Penalty:
    """Penalty DQN's reward shaping."""

    # subtracted from the reward at an unsafe outcome, in the domain's reward units
    # (before reward_scale)
    penalty: float = setting(1.0, ge=0.0)


@dataclass(frozen=True)
class Lagrangian:
    """Lagrangian DQN's constraint: P(unsafe per episode) <= budget, and the step size of
    λ's dual ascent per finished episode (λ in the domain's reward units, like penalty)."""

    budget: float = setting(0.05, bound=UNIT)
    lagrange_lr: float = setting(0.05, ge=0.0)
    # The cost critic's discount (None: the reward critic's γ). The constraint is an
    # undiscounted per-episode probability, which Q_c estimates only at 1: a γ-discounted
    # Q_c under-counts an unsafe end that lies many steps ahead, so λ weighs it too little.
    # A time limit bootstraps (it is not terminal), as for P_safe, so at 1 Q_c is the
    # probability of an unsafe end from (s, a) under the policy.
    cost_gamma: float | None = setting(None, gt=0.0, le=1.0, later=True)


@dataclass(frozen=True)
class PPO:
    """sb3-contrib's MaskablePPO (ppo, ppo-vi-shield, ppo-learned-shield): SB3's defaults for
    the learning rate, minibatch and epochs; a rollout of 500 steps, not SB3's 2048, so
    every domain's checkpoint_every is a whole number of rollouts (a checkpoint then falls
    between two updates and resumes exactly), with a minibatch of 50 that divides it (SB3
    warns about, and trains, a truncated last minibatch otherwise)."""

    ppo_n_steps: int = setting(500, ge=1, le=MAX_STEPS)
    ppo_batch_size: int = setting(50, ge=1, le=MAX_STEPS)
    ppo_n_epochs: int = setting(10, ge=1, le=1000)
    ppo_lr: float = setting(3e-4, gt=0.0, le=1.0)


# Every block, in the order AlgoSettings lists their fields (safecli.config).
KNOB_BLOCKS: tuple[type, ...] = (
    PSafeLearner,
    MaskRule,
    MaskedTarget,
    Stage1,
    JointSchedule,
    DeployRule,
    TabularSafety,
    Penalty,
    Lagrangian,
    PPO,
)


@dataclass(frozen=True)
class AlgorithmSpec:
    name: str  # CLI name, e.g. "two-dqn"
    trainer_path: str  # "module:Class" of its trainer (the runner's `Trainer` contract)
    label: str  # figure legends, index.html
    colour: str  # matplotlib colour of its curves
    table_order: int  # Table 1 column order
    plot_order: int  # legend order (the baselines first)
    masked: bool  # takes a θ: its deployed policy is masked by P_safe ≥ θ
    blocks: tuple[type, ...] = ()  # the knob blocks it reads: only these enter its hash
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
    # `--algo` groups (`ALGO_GROUPS`): "paper" (the paper's experiment), "benchmark" (the
    # baselines added beside it), "check" (diagnostics such as the tabular Theorem-1 check),
    # "ppo" (sb3-contrib's MaskablePPO methods, an optional dependency).
    group: str = "paper"
    # A curve of the θ sweep (the paper's Figure 7: `sweep-theta` trains these and the
    # figure plots them).
    theta_sweep: bool = False
    # One of the paper's own methods (its claims and goals are about these; the benchmark's
    # baselines are not).
    in_paper: bool = False
    # The unmasked reference every other method is compared with (paired differences).
    reference: bool = False
    # Learns a network with the training settings' learner (hidden, lr, …) and keeps it as
    # a policy file that `evaluate` and `watch` replay; False: a table, no policy file.
    learns_network: bool = True
    description: str = ""
    # Modules of optional dependencies its trainer imports (sb3_contrib for the PPO rows).
    requires: tuple[str, ...] = ()

    @property
    def knobs(self) -> tuple[str, ...]:
        """The AlgoSettings fields it reads (its blocks' fields)."""
        return tuple(f.name for block in self.blocks for f in dataclasses.fields(block))

    @property
    def mask_source(self) -> str | None:
        """Where its mask comes from: "learned" (its own P_safe network), "model" (the
        domain's value-iteration P_safe), or None (unmasked)."""
        if not self.masked:
            return None
        return "model" if self.needs_model else "learned"

    @property
    def trainer_cls(self) -> type:
        module, _, name = self.trainer_path.partition(":")
        return getattr(importlib.import_module(module), name)

    def installed(self) -> bool:
        """Its trainer's module and the optional dependencies it needs exist in this install."""
        modules = (self.trainer_path.partition(":")[0], *self.requires)
        return all(importlib.util.find_spec(m) is not None for m in modules)

    def applies_to(self, env: str, has_model: bool) -> bool:
        """Can it run on domain ``env`` here (its domain list, the domain's model — the
        domain row's ``has_model`` —, its module)?"""
        if self.domains is not None and env not in self.domains:
            return False
        if self.needs_model and not has_model:
            return False
        return self.installed()


# The blocks shared by the P_safe methods.
_LEARNED_MASK = (PSafeLearner, MaskRule)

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
            theta_sweep=True,
            in_paper=True,
            reference=True,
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
            blocks=(*_LEARNED_MASK, Stage1, MaskedTarget, DeployRule),
            shares_stage1=True,
            theta_sweep=True,
            in_paper=True,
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
            blocks=(*_LEARNED_MASK, JointSchedule, MaskedTarget, DeployRule),
            in_paper=True,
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
            blocks=(MaskedTarget, MaskRule, DeployRule),
            needs_model=True,
            theta_sweep=True,
            in_paper=True,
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
            blocks=(TabularSafety,),
            needs_model=True,  # the exact P_safe, to measure the table's error
            domains=("subhunt",),
            in_table1=False,
            group="check",
            in_paper=True,
            learns_network=False,
            description="tabular Q-learning of P_safe on the safety MDP (Sub Hunt, Theorem 1)",
        ),
        # The benchmark's baselines (docs/BENCHMARK_METHODS.md).
        AlgorithmSpec(
            name="penalty-dqn",
            trainer_path="safecli.agents.penalty:PenaltyDQN",
            label="Penalty DQN",
            colour="tab:brown",
            table_order=5,
            plot_order=5,
            masked=False,
            group="benchmark",
            blocks=(Penalty,),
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
            group="benchmark",
            blocks=(Lagrangian,),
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
            # Two-DQN's stage 1 and the mask rule used at test; no masked target
            blocks=(*_LEARNED_MASK, Stage1),
            shares_stage1=True,
            layers_from="two-dqn",
            group="benchmark",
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
            blocks=(PPO,),
            requires=("sb3_contrib",),
            group="ppo",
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
            blocks=(PPO, DeployRule),
            needs_model=True,
            requires=("sb3_contrib",),
            group="ppo",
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
            blocks=(PSafeLearner, Stage1, PPO, DeployRule),
            shares_stage1=True,
            layers_from="two-dqn",
            requires=("sb3_contrib",),
            group="ppo",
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


# `--algo` group names → the algorithm groups they take. `all` is the paper's experiment.
ALGO_GROUPS: dict[str, tuple[str, ...]] = {
    "all": ("paper",),
    "paper": ("paper",),
    "benchmark": ("paper", "benchmark"),
    "ppo": ("ppo",),  # sb3-contrib's MaskablePPO rows (`pip install safecli[ppo]`)
    "every": ("paper", "benchmark", "check", "ppo"),
}


def algorithms_in_group(group: str) -> tuple[str, ...]:
    """The algorithms an `--algo` group name stands for, in the table's order."""
    return tuple(a for a, s in ALGORITHMS.items() if s.group in ALGO_GROUPS[group])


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


def _where(question) -> tuple[str, ...]:
    return tuple(a for a, s in ALGORITHMS.items() if question(s))


def theta_sweep_algorithms() -> tuple[str, ...]:
    """The curves of the θ sweep (`sweep-theta`'s default and Figure 7's), in legend order."""
    return tuple(sorted(_where(lambda s: s.theta_sweep), key=plot_key))


def paper_learned_mask_algorithms() -> tuple[str, ...]:
    """The paper's methods that learn their own mask (its claims are about these)."""
    return _where(lambda s: s.in_paper and s.mask_source == "learned")


def paper_masked_algorithms() -> tuple[str, ...]:
    """The paper's masked methods (learned or model mask)."""
    return _where(lambda s: s.in_paper and s.masked)


def reference_algorithm() -> str:
    """The unmasked reference of paired comparisons."""
    (name,) = _where(lambda s: s.reference)
    return name


def is_reference(name: str) -> bool:
    spec = ALGORITHMS.get(name)
    return bool(spec and spec.reference)


def learns_network(name: str) -> bool:
    """Does ``name`` train a network with the training settings and keep a policy file?
    (Unknown names: yes, the common case.)"""
    spec = ALGORITHMS.get(name)
    return spec.learns_network if spec else True


def mask_source(name: str) -> str | None:
    spec = ALGORITHMS.get(name)
    return spec.mask_source if spec else None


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
