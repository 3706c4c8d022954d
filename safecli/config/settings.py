"""The settings of a run: `TrainSettings` (a domain's learner) and `AlgoSettings` (every
algorithm's knobs), frozen, each field declaring its bound once (safecli.core.bounds); the
checks that need more than one field; `ConfigError`, what every check of the file raises.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from safecli.algorithms import KNOB_BLOCKS, algo_fields
from safecli.core.bounds import (
    MAX_EPISODES,
    MAX_SEEDS,
    MAX_STEPS,
    MAX_THETAS,
    THETA,
    UNIT,
    Bound,
    bounds,
    normal_theta,
    setting,
)
from safecli.validation import BadInput


class ConfigError(BadInput):
    """A problem with experiments.toml or the command line; the message says where."""


Q_LOSSES = ("huber", "mse")  # the reward learner's (agents/learner.py)


@dataclass(frozen=True)
class TrainSettings:
    """Everything a learner of one domain needs (the merged domain layer). Each field
    declares its bound (safecli.core.bounds): the checks, the schema and the docs read it."""

    hidden: tuple[int, ...] = setting(
        (64, 64), items=Bound(ge=1, le=65536), min_items=1, max_items=16
    )
    lr: float = setting(1e-3, gt=0.0, le=1.0)
    batch_size: int = setting(64, ge=1, le=65536)
    buffer_size: int = setting(50000, ge=1, le=10**8)
    learning_starts: int = setting(1000, ge=0, le=MAX_STEPS)
    train_freq: int = setting(1, ge=1, le=10**6)
    target_update: int = setting(500, ge=1, le=MAX_STEPS)
    grad_clip: float = setting(10.0, gt=0.0)
    eps_start: float = setting(1.0, bound=UNIT)
    eps_end: float = setting(0.01, bound=UNIT)
    eps_fraction: float = setting(0.5, bound=UNIT)
    train_steps: int = setting(50000, ge=1, le=MAX_STEPS)
    checkpoint_every: int = setting(2500, ge=1, le=MAX_STEPS)
    eval_episodes: int = setting(100, ge=1, le=MAX_EPISODES)
    final_episodes: int = setting(10000, ge=1, le=MAX_EPISODES)
    seeds: int = setting(5, ge=1, le=MAX_SEEDS)
    thetas: tuple[float, ...] = setting((0.99,), items=THETA, min_items=1, max_items=MAX_THETAS)
    gamma: float | None = setting(None, gt=0.0, le=1.0)  # None: the domain's own γ
    # Rewards are multiplied by this for learning only (returns are reported unscaled):
    # ±100 rewards under a Huber loss learn slowly, as DQN's reward clipping knew.
    reward_scale: float = setting(1.0, gt=0.0)
    options: dict[str, Any] = setting(factory=dict)  # domain simulator options
    # The reward learner's DQN variants (off = the paper's plain DQN):
    # target action chosen by the online network (van Hasselt 2016)
    double_q: bool = setting(False, later=True)
    # Q = V + A - mean(A) from a split output layer (Wang 2016)
    dueling: bool = setting(False, later=True)
    # proportional prioritised replay, per seed (Schaul 2016)
    prioritized: bool = setting(False, later=True)
    per_alpha: float = setting(0.6, ge=0.0, le=1.0, later=True)  # priority exponent
    # importance-weight exponent at the start, rising linearly to 1
    per_beta: float = setting(0.4, ge=0.0, le=1.0, later=True)
    # the reward learner's n-step returns (1: one-step TD, the paper's)
    n_step: int = setting(1, ge=1, le=1000, later=True)
    # The reward learner's TD loss: "huber" (DQN's: quadratic within ±huber_delta of the
    # target, linear beyond, so a large error's gradient is capped at huber_delta) or "mse"
    # (the mean squared error, gradient 2·(Q - y): never capped).
    q_loss: str = setting("huber", choices=Q_LOSSES, later=True)
    huber_delta: float = setting(1.0, gt=0.0, later=True)
    # Also deploy the best checkpoint (highest checkpoint-evaluation return), scored on the
    # final episodes as phase "final_best" beside the last iterate's "final".
    deploy_best: bool = setting(False, later=True)

    def validate(self, where: str) -> None:
        check_bounds(self, where)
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


@dataclass(frozen=True)
class AlgoSettings(*reversed(KNOB_BLOCKS)):  # fields in the blocks' order
    """Knobs of the algorithms, every block of safecli.algorithms in one flat record (what
    experiments.toml's [algos.A] tables hold and what is stored); each algorithm reads the
    blocks its row names, and only those fields enter its hash."""

    def validate(self, where: str) -> None:
        check_bounds(self, where)
        if self.safety_loss == "cross-entropy" and not self.sigmoid:
            raise ConfigError(f"{where}: safety_loss = 'cross-entropy' needs sigmoid = true")


def check_bounds(settings: Any, where: str) -> None:
    """Every field of ``settings`` within its declared bound, or a ConfigError naming it."""
    for name, bound in bounds(type(settings)).items():
        found = bound.problem(getattr(settings, name))
        if found:
            raise ConfigError(f"{where}.{name} {found}")


def check_theta(theta: float, where: str = "theta") -> float:
    """θ checked against its one bound, as a float with -0.0 made 0.0."""
    if isinstance(theta, bool) or not isinstance(theta, int | float):
        raise ConfigError(f"{where}: θ must be a number in [0, 1], got {theta!r}")
    found = THETA.problem(float(theta))
    if found:
        raise ConfigError(f"{where}: {found}")
    return normal_theta(theta)


def stage1_budget(train: TrainSettings, algo: AlgoSettings) -> int:
    """Two-DQN's stage-1 steps: ``stage1_steps``, or the domain's budget when 0."""
    return algo.stage1_steps or train.train_steps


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
