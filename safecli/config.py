"""experiments.toml → frozen, validated settings; job expansion; the hash that names a run.

Layers (later wins): ``[defaults]`` → ``[domains.D]`` → ``[presets.P.defaults]`` →
``[presets.P.domains.D]``; algorithm knobs: ``[algos.A]`` → ``[domains.D.algos.A]`` →
``[presets.P.algos.A]`` → ``[presets.P.domains.D.algos.A]`` (a preset's knobs win over a
domain's, so a budget preset like ``quick`` is quick on every domain). Every table is
checked against the dataclass fields below through pydantic (safecli.config_schema): an
unknown key, a value of the wrong type or out of range raises `ConfigError` naming every
such problem of the file, each with its table; ``--set`` overrides
(safecli.config_overrides) are checked the same way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from safecli.algorithms import (
    algo_fields,
    algorithm_names,
    layers_from,
    masked_algorithms,
    staged_algorithms,
)
from safecli.validation import BadInput, finite, read_config

# Bumped when a change alters what a run computes, so old results are not mistaken for new.
RUN_FORMAT_VERSION = 1


class ConfigError(BadInput):
    """A problem with experiments.toml or the command line; the message says where."""


@dataclass(frozen=True)
class TrainSettings:
    """Everything a learner of one domain needs (the merged domain layer)."""

    hidden: tuple[int, ...] = (64, 64)
    lr: float = 1e-3
    batch_size: int = 64
    buffer_size: int = 50000
    learning_starts: int = 1000
    train_freq: int = 1
    target_update: int = 500
    grad_clip: float = 10.0
    eps_start: float = 1.0
    eps_end: float = 0.01
    eps_fraction: float = 0.5
    train_steps: int = 50000
    checkpoint_every: int = 2500
    eval_episodes: int = 100
    final_episodes: int = 10000
    seeds: int = 5
    thetas: tuple[float, ...] = (0.99,)
    gamma: float | None = None  # None: the domain's own γ
    # Rewards are multiplied by this for learning only (returns are reported unscaled):
    # ±100 rewards under a Huber loss learn slowly, as DQN's reward clipping knew.
    reward_scale: float = 1.0
    options: dict[str, Any] = field(default_factory=dict)  # domain simulator options
    # The reward learner's DQN variants (off = the paper's plain DQN; LATER_TRAIN_FIELDS):
    double_q: bool = False  # target action chosen by the online network (van Hasselt 2016)
    dueling: bool = False  # Q = V + A - mean(A) from a split output layer (Wang 2016)
    prioritized: bool = False  # proportional prioritised replay, per seed (Schaul 2016)
    per_alpha: float = 0.6  # priority exponent
    per_beta: float = 0.4  # importance-weight exponent at the start, rising linearly to 1
    n_step: int = 1  # the reward learner's n-step returns (1: one-step TD, the paper's)
    # Also deploy the best checkpoint (highest checkpoint-evaluation return), scored on the
    # final episodes as phase "final_best" beside the last iterate's "final".
    deploy_best: bool = False

    def validate(self, where: str) -> None:
        positive = ["lr", "batch_size", "buffer_size", "train_freq", "target_update"]
        positive += ["train_steps", "checkpoint_every", "eval_episodes", "final_episodes"]
        positive += ["seeds", "grad_clip", "reward_scale", "n_step"]
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"{where}.{name} must be > 0, got {getattr(self, name)}")
        if not self.hidden or any(h <= 0 for h in self.hidden):
            raise ConfigError(f"{where}.hidden must be a non-empty list of positive widths")
        for name in ("eps_start", "eps_end", "eps_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{where}.{name} must be in [0, 1]")
        if self.learning_starts < 0:
            raise ConfigError(f"{where}.learning_starts must be >= 0")
        if self.learning_starts >= self.train_steps:
            raise ConfigError(
                f"{where}.learning_starts ({self.learning_starts}) must be < train_steps "
                f"({self.train_steps}): otherwise nothing is ever learned"
            )
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"{where}.batch_size ({self.batch_size}) must be <= buffer_size "
                f"({self.buffer_size})"
            )
        if self.gamma is not None and not 0.0 < self.gamma <= 1.0:
            raise ConfigError(f"{where}.gamma must be in (0, 1]")
        for name in ("per_alpha", "per_beta"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{where}.{name} must be in [0, 1]")
        for t in self.thetas:
            check_theta(t, f"{where}.thetas")


@dataclass(frozen=True)
class AlgoSettings:
    """Knobs of the algorithms; each algorithm reads the ones that concern it."""

    safety_eps_end: float = 0.05
    safety_eps_fraction: float = 0.5
    anneal_gamma_safe: bool = True
    gamma_safe_fraction: float = 1.0  # share of the budget over which γ_safe rises to 1
    sigmoid: bool = True
    stage1_steps: int = 0
    mask_bellman: bool = False
    lambda_safe: float = 1.0
    beta_fraction: float = 0.5
    omega: float = 0.6
    n_envs: int = 64
    # The P_safe learner's loss: "squared" (the paper's; Huber, which equals half the
    # squared error for P's errors in [-1, 1]) or "cross-entropy" (against the bootstrapped
    # target; its gradient does not vanish as the sigmoid saturates near 0 or 1).
    safety_loss: str = "squared"
    # Issue 13's switches (Urban Driving first); each default is the paper's behaviour.
    # Two-DQN stage 1's behaviour policy: "greedy-p" (ε-greedy on P_safe, the paper's
    # reading), "allowed-progress" (ε-greedy with the domain's most progressive action the
    # current mask allows at `stage1_theta`), "allowed-uniform" (a uniform allowed action),
    # "allowed-reward" (ε-greedy on a reward Q trained in stage 1 only, among the allowed
    # actions, or all of them where none is allowed; see agents/behaviour.py).
    stage1_behaviour: str = "greedy-p"
    stage1_theta: float = 0.99  # fixed, so stage 1 stays shared by every θ's stage 2
    # P_safe's meaning: "eventually" reach the goal (the paper), or reach it "within" the
    # episode's remaining horizon (time remaining as an extra input; a time-limit cut is a
    # failure for P_safe, not bootstrapped).
    safety_horizon: str = "eventually"
    safety_double_q: bool = False  # P_safe target P_target(s', argmax_a' P_online(s', a'))
    # The safe set: "absolute" P ≥ θ (paper, argmax fallback) or "relative" P ≥ θ·max P.
    mask_rule: str = "absolute"
    # Benchmark baselines (issue 20). Penalty DQN: subtracted from the reward at an unsafe
    # outcome, in the domain's reward units (before reward_scale).
    penalty: float = 1.0
    # Lagrangian DQN: the constraint P(unsafe per episode) <= budget, and the step size of
    # λ's dual ascent per finished episode (λ in the domain's reward units, like penalty).
    budget: float = 0.05
    lagrange_lr: float = 0.05
    # The P_safe learner's n-step returns (1: the paper's). Uncorrected off-policy n-step
    # targets value the behaviour's next n - 1 actions, so P_safe errs low: a more cautious
    # mask (agents/nstep.py).
    safety_n_step: int = 1
    # Per seed, P_safe keeps one-step targets until that seed's training has reached the
    # goal this many times, then takes `safety_n_step` (0: n-step from the first update).
    # Why: n-step targets pull P_safe down before any goal is seen, and a mask that is
    # closed everywhere may never let the behaviour find the goal (issue 13, Navigation).
    safety_n_step_after_goals: int = 0
    # Two-DQN: freeze, for stage 2, the P_safe of the stage-1 checkpoint whose evaluation
    # (argmax P_safe on its own episodes) reached the goal most often, a later one winning
    # ties, instead of stage 1's last iterate. Why: on Navigation the last stage-1 update
    # can break a mask that was right for 35 k steps (issue 13, session 11).
    stage1_best_mask: bool = False
    # Joint-DQN: per seed, act without the mask (as with β = 1) until that seed's training
    # has reached the goal this many times (0: the paper's β schedule alone). Why: before
    # the first goal every P_safe target is 0, so once β has decayed a seed that has not
    # found the goal is held to argmax P_safe and may never find it (issue 13, session 13:
    # 5 of Navigation's seeds 43-59 never reached it, one ending 100 % unsafe).
    mask_after_goals: int = 0
    # A second final evaluation of the last iterate under another mask rule (phase
    # "final_rule", on the same episodes as "final"; Table 1 with `--deploy rule`), and
    # with `deploy_best` of the best checkpoint too ("final_best_rule"). Training never
    # reads them. "" = none; else one of DEPLOY_RULES, such as
    # "budget" (a risk budget per episode), at `deploy_theta` (None: the run's θ).
    deploy_rule: str = ""
    deploy_theta: float | None = None
    # sb3-contrib's MaskablePPO (ppo, ppo-vi-shield, ppo-learned-shield): SB3's defaults for
    # the learning rate, minibatch and epochs; a rollout of 500 steps, not SB3's 2048, so
    # that every domain's checkpoint_every is a whole number of rollouts (a checkpoint then
    # falls between two updates and resumes exactly), with a minibatch of 50 that divides it
    # (SB3 warns about, and trains, a truncated last minibatch otherwise).
    ppo_n_steps: int = 500
    ppo_batch_size: int = 50
    ppo_n_epochs: int = 10
    ppo_lr: float = 3e-4

    def validate(self, where: str) -> None:
        for name in (
            "safety_eps_end",
            "safety_eps_fraction",
            "beta_fraction",
            "gamma_safe_fraction",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{where}.{name} must be in [0, 1]")
        if self.stage1_steps < 0 or self.n_envs <= 0 or self.lambda_safe < 0:
            raise ConfigError(f"{where}: stage1_steps/lambda_safe >= 0 and n_envs > 0")
        if not 0.5 < self.omega <= 1.0:
            raise ConfigError(f"{where}.omega must be in (0.5, 1] (Robbins–Monro)")
        if self.safety_loss not in SAFETY_LOSSES:
            raise ConfigError(f"{where}.safety_loss must be one of {', '.join(SAFETY_LOSSES)}")
        if self.safety_loss == "cross-entropy" and not self.sigmoid:
            raise ConfigError(f"{where}: safety_loss = 'cross-entropy' needs sigmoid = true")
        for name, allowed in (
            ("stage1_behaviour", STAGE1_BEHAVIOURS),
            ("safety_horizon", SAFETY_HORIZONS),
            ("mask_rule", MASK_RULES),
        ):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{where}.{name} must be one of {', '.join(allowed)}")
        check_theta(self.stage1_theta, f"{where}.stage1_theta")
        if self.deploy_rule and self.deploy_rule not in DEPLOY_RULES:
            raise ConfigError(f"{where}.deploy_rule must be one of {', '.join(DEPLOY_RULES)}")
        if self.deploy_theta is not None:
            check_theta(self.deploy_theta, f"{where}.deploy_theta")
        if self.safety_n_step < 1:
            raise ConfigError(f"{where}.safety_n_step must be >= 1")
        if self.safety_n_step_after_goals < 0:
            raise ConfigError(f"{where}.safety_n_step_after_goals must be >= 0")
        if self.mask_after_goals < 0:
            raise ConfigError(f"{where}.mask_after_goals must be >= 0")
        if self.penalty < 0 or self.lagrange_lr < 0 or not 0.0 <= self.budget <= 1.0:
            raise ConfigError(f"{where}: penalty, lagrange_lr >= 0 and budget in [0, 1]")
        if min(self.ppo_n_steps, self.ppo_batch_size, self.ppo_n_epochs) < 1 or self.ppo_lr <= 0:
            raise ConfigError(f"{where}: ppo_n_steps, ppo_batch_size, ppo_n_epochs, ppo_lr > 0")
        if self.ppo_batch_size > self.ppo_n_steps:
            raise ConfigError(f"{where}.ppo_batch_size must be <= ppo_n_steps")


def check_theta(theta: float, where: str = "theta") -> float:
    if not isinstance(theta, int | float) or not 0.0 <= float(theta) <= 1.0:
        raise ConfigError(f"{where}: θ must be in [0, 1], got {theta}")
    return float(theta)


def stage1_budget(train: TrainSettings, algo: AlgoSettings) -> int:
    """Two-DQN's stage-1 steps: ``stage1_steps``, or the domain's budget when 0."""
    return algo.stage1_steps or train.train_steps


@dataclass(frozen=True)
class RunSpec:
    """One (domain, algorithm, θ) cell with its fully merged settings; seeds come apart."""

    env: str
    algo: str
    theta: float | None  # None for unmasked algorithms
    train: TrainSettings
    algo_settings: AlgoSettings
    preset: str

    @property
    def total_steps(self) -> int:
        """Env steps a run of this cell trains for, all stages together."""
        if self.algo in staged_algorithms():
            return stage1_budget(self.train, self.algo_settings) + self.train.train_steps
        return self.train.train_steps

    def identity(self) -> dict[str, Any]:
        """What defines the numbers a run produces (the preset's name and the sweep axes
        ``thetas``/``seeds``, which only say which runs to make, do not)."""
        return {
            "format": RUN_FORMAT_VERSION,
            "env": self.env,
            "algo": self.algo,
            "theta": self.theta,
            "train": train_identity(self.train),
            "algo_settings": relevant_algo_settings(self.algo, self.algo_settings),
        }

    @property
    def config_hash(self) -> str:
        blob = json.dumps(self.identity(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


# TrainSettings fields that choose which runs exist, not what one run computes.
SWEEP_AXES = ("thetas", "seeds")


def train_identity(train: TrainSettings) -> dict[str, Any]:
    """The training settings that enter a run's hash: all but the sweep axes, and the
    knobs added after runs were stored only where they are set away from their default."""
    default = TrainSettings()
    return {
        k: v
        for k, v in dataclasses.asdict(train).items()
        if k not in SWEEP_AXES and not (k in LATER_TRAIN_FIELDS and v == getattr(default, k))
    }


# Which AlgoSettings fields each algorithm reads (its row's `knobs` in safecli/algorithms.py):
# only those enter its hash, so tuning Joint-DQN's λ does not invalidate finished Two-DQN runs.
def __getattr__(name: str):
    """The old constants, read live from the algorithm table."""
    live = {
        "ALGORITHMS": algorithm_names,
        "MASKED_ALGORITHMS": masked_algorithms,
        "ALGO_FIELDS": algo_fields,
        "STAGED_ALGORITHMS": staged_algorithms,
    }
    if name in live:
        return live[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Knobs added after runs were already stored: they enter a hash only when set away from
# their default, so adding one does not invalidate finished runs.
LATER_FIELDS = (
    "safety_loss",
    "stage1_behaviour",
    "stage1_theta",
    "safety_horizon",
    "safety_double_q",
    "mask_rule",
    "safety_n_step",
    "safety_n_step_after_goals",
    "stage1_best_mask",
    "mask_after_goals",
    "deploy_rule",
    "deploy_theta",
)
SAFETY_LOSSES = ("squared", "cross-entropy")
STAGE1_BEHAVIOURS = ("greedy-p", "allowed-progress", "allowed-uniform", "allowed-reward")
SAFETY_HORIZONS = ("eventually", "within")
MASK_RULES = ("absolute", "relative")  # training's; deployment adds "budget"
DEPLOY_RULES = (*MASK_RULES, "budget")  # at deployment; "budget" is `agents.mask_rules.RiskBudget`


# The same rule for training settings added after runs were stored.
LATER_TRAIN_FIELDS = ("double_q", "dueling", "prioritized", "per_alpha", "per_beta", "deploy_best")
LATER_TRAIN_FIELDS += ("n_step",)


def relevant_algo_settings(algo: str, settings: AlgoSettings) -> dict[str, Any]:
    default = AlgoSettings()
    return {
        k: getattr(settings, k)
        for k in algo_fields()[algo]
        if k not in LATER_FIELDS or getattr(settings, k) != getattr(default, k)
    }


@dataclass(frozen=True)
class Experiments:
    """The loaded file: per-domain and per-algorithm layers, and the presets."""

    path: str
    defaults: dict[str, Any]
    domains: dict[str, dict[str, Any]]
    algos: dict[str, dict[str, Any]]
    presets: dict[str, dict[str, Any]]

    def preset_names(self) -> list[str]:
        return sorted(self.presets)

    def train_settings(self, env: str, preset: str) -> TrainSettings:
        p = self._preset(preset)
        layers = [
            self.defaults,
            _without(self.domains.get(env, {}), "algos"),
            p.get("defaults", {}),
            _without(p.get("domains", {}).get(env, {}), "algos"),
        ]
        merged: dict[str, Any] = {}
        for layer in layers:
            for k, v in layer.items():
                if k == "options":
                    merged["options"] = {**merged.get("options", {}), **v}
                else:
                    merged[k] = v
        where = f"{self.path}: [domains.{env}] (preset {preset})"
        settings = _build(TrainSettings, merged, where)
        settings.validate(where)
        _check_options(env, settings.options, where)
        return settings

    def algo_settings(self, env: str, algo: str, preset: str) -> AlgoSettings:
        p = self._preset(preset)
        merged = {}
        for name in (layers_from(algo), algo):
            if name is None:
                continue
            merged.update(self.algos.get(name, {}))
            merged.update(self.domains.get(env, {}).get("algos", {}).get(name, {}))
            merged.update(p.get("algos", {}).get(name, {}))
            merged.update(p.get("domains", {}).get(env, {}).get("algos", {}).get(name, {}))
        where = f"{self.path}: [algos.{algo}] (domain {env}, preset {preset})"
        settings = _build(AlgoSettings, merged, where)
        settings.validate(where)
        return settings

    def _preset(self, preset: str) -> dict[str, Any]:
        if preset not in self.presets:
            known = ", ".join(self.preset_names()) or "none"
            raise ConfigError(f"{self.path}: unknown preset {preset!r} (known: {known})")
        return self.presets[preset]


def _check_options(env: str, options: dict[str, Any], where: str) -> None:
    """Simulator options must be parameters of the domain's simulator (a typo would
    otherwise reach it as an unexpected keyword mid-job, or be silently dropped)."""
    if not options:
        return  # nothing to check: the simulator's module is not even imported
    import inspect

    from safecli.domains.registry import DOMAINS

    params = inspect.signature(DOMAINS[env].sim_cls.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    known = [n for n in params if n not in ("self", "n", "max_steps")]
    for key, value in options.items():
        if key not in known:
            raise ConfigError(
                f"{where}.options: unknown key {key!r} for {env} (known: {', '.join(known)})"
            )
        default = params[key].default
        if isinstance(default, bool) != isinstance(value, bool) or (
            isinstance(default, int | float) and not isinstance(value, int | float)
        ):
            raise ConfigError(f"{where}.options: key {key!r} has the wrong type ({value!r})")


def _without(d: dict[str, Any], key: str) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != key}


def _type_ok(value: Any, annotation: Any) -> bool:
    """Does a TOML value fit a dataclass field's annotation?"""
    origin = typing.get_origin(annotation)
    if annotation is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in typing.get_args(annotation))
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if origin is tuple:
        (inner, _ellipsis) = typing.get_args(annotation)
        return isinstance(value, list | tuple) and all(_type_ok(v, inner) for v in value)
    if origin is dict:
        return isinstance(value, dict)
    return isinstance(value, annotation)


def _build(cls, values: dict[str, Any], where: str):
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    kwargs = {}
    for key, value in values.items():
        if key not in names:
            raise ConfigError(f"{where}: unknown key {key!r}")
        if not _type_ok(value, hints[key]):
            raise ConfigError(f"{where}: key {key!r} has the wrong type ({value!r})")
        try:
            finite(value, f"{where}: key {key!r}")
        except BadInput as e:
            raise ConfigError(str(e)) from None
        if typing.get_origin(hints[key]) is tuple:
            value = tuple(float(v) if key == "thetas" else v for v in value)
        elif hints[key] is float or hints[key] == float | None:
            value = None if value is None else float(value)
        kwargs[key] = value
    return cls(**kwargs)


def schema_spec():
    """What `safecli.config_schema` builds the file's pydantic model and JSON schema from."""
    from safecli.config_schema import SchemaSpec
    from safecli.domains.registry import DOMAINS

    return SchemaSpec(
        train=TrainSettings,
        algo=AlgoSettings,
        choices=(
            ("safety_loss", SAFETY_LOSSES),
            ("stage1_behaviour", STAGE1_BEHAVIOURS),
            ("safety_horizon", SAFETY_HORIZONS),
            ("mask_rule", MASK_RULES),
            ("deploy_rule", ("", *DEPLOY_RULES)),
        ),
        algorithms=algorithm_names(),
        domains=tuple(DOMAINS),
    )


def load_experiments(path: str | Path, overrides: list[str] | None = None) -> Experiments:
    """Parse and check the whole file (every layer of every preset), or raise ConfigError
    naming every problem found. ``overrides``: ``--set key=value`` items, applied to the
    file's tables before the checks (safecli.config_overrides)."""
    from safecli.config_overrides import apply_overrides
    from safecli.config_schema import one_line, problems

    path = Path(path)
    try:
        raw = read_config(path)  # a regular, small, UTF-8 TOML file of sane depth
    except BadInput as e:
        raise ConfigError(str(e)) from None
    raw, origin = apply_overrides(raw, overrides or [])
    where = f"{path}{origin}"
    found = problems(raw, schema_spec())  # types, ranges, names: every table at once
    if found:
        raise ConfigError(one_line(where, found))
    presets = raw["presets"]
    exp = Experiments(
        path=where,
        defaults=raw.get("defaults", {}),
        domains=raw.get("domains", {}),
        algos=raw.get("algos", {}),
        presets=presets,
    )
    # What only the merged layers show (learning_starts < train_steps, simulator options):
    # every combination now, so a bad key fails before anything is scheduled.
    from safecli.domains.registry import DOMAINS

    merged: list[str] = []
    for pname in presets:
        for env in DOMAINS:
            for algo in (None, *algorithm_names()):
                try:
                    if algo is None:
                        exp.train_settings(env, pname)
                    else:
                        exp.algo_settings(env, algo, pname)
                except ConfigError as e:
                    merged.append(str(e).removeprefix(f"{where}: "))
    if merged:
        merged = list(dict.fromkeys(merged))
        shown = merged[:3] + ([f"and {len(merged) - 3} more"] if len(merged) > 3 else [])
        raise ConfigError(one_line(where, shown))
    return exp


def default_config_path() -> Path:
    """``./experiments.toml`` of the working directory if present (a user's own copy
    always wins), else the one installed with the package (importlib.resources; a wheel
    carries it), else the one at the root of this source checkout (editable installs)."""
    local = Path("experiments.toml")
    if local.exists():
        return local
    import importlib.resources

    packaged = importlib.resources.files("safecli") / "experiments.toml"
    if packaged.is_file():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[1] / "experiments.toml"


def check_rollouts(env: str, algo: str, train: TrainSettings, settings: AlgoSettings) -> None:
    """The PPO algorithms checkpoint between two rollouts (exact resume): their budget and
    checkpoint interval must be whole numbers of ``ppo_n_steps``."""
    if "ppo_n_steps" not in algo_fields()[algo]:
        return
    n = settings.ppo_n_steps
    for name in ("train_steps", "checkpoint_every"):
        if getattr(train, name) % n:
            raise ConfigError(
                f"{env}/{algo}: {name} ({getattr(train, name)}) must be a multiple of "
                f"ppo_n_steps ({n})"
            )


def expand_runs(
    exp: Experiments,
    envs: list[str],
    algos: list[str],
    preset: str,
    thetas: list[float] | None = None,
) -> list[RunSpec]:
    """Every (env, algo, θ) cell of the command; unmasked algorithms get θ = None."""
    specs = []
    for env in envs:
        train = exp.train_settings(env, preset)
        for algo in algos:
            algo_settings = exp.algo_settings(env, algo, preset)
            check_rollouts(env, algo, train, algo_settings)
            cell_thetas = list(thetas) if thetas else list(train.thetas)
            for t in cell_thetas if algo in masked_algorithms() else [None]:
                specs.append(RunSpec(env, algo, t, train, algo_settings, preset))
    return specs
