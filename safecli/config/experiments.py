"""experiments.toml → frozen, validated settings; job expansion; the hash that names a run.

Layers (later wins): ``[defaults]`` → ``[domains.D]`` → ``[presets.P.defaults]`` →
``[presets.P.domains.D]``; algorithm knobs: ``[algos.A]`` → ``[domains.D.algos.A]`` →
``[presets.P.algos.A]`` → ``[presets.P.domains.D.algos.A]`` (a preset's knobs win over a
domain's, so a budget preset like ``quick`` is quick on every domain). An algorithm's
tables may also hold training settings, for that algorithm only: each wins over the
domain layer of its own level (the file's, or the preset's), and a preset's layers still
win over the file's (`Experiments.train_settings`). Every table is
checked against the dataclass fields below through pydantic (safecli.config.schema): an
unknown key, a value of the wrong type or out of range raises `ConfigError` naming every
such problem of the file, each with its table; ``--set`` overrides
(safecli.config.overrides) are checked the same way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from safecli.algorithms import (
    KNOB_BLOCKS,
    algo_fields,
    algorithm_names,
    layers_from,
    masked_algorithms,
    staged_algorithms,
)
from safecli.bounds import (
    MAX_EPISODES,
    MAX_SEEDS,
    MAX_STEPS,
    MAX_THETAS,
    THETA,
    UNIT,
    Bound,
    bounds,
    later_fields,
    normal_theta,
    setting,
)
from safecli.validation import BadInput, finite, read_config

# Bumped when a change alters what a run computes, so old results are not mistaken for new.
RUN_FORMAT_VERSION = 1


class ConfigError(BadInput):
    """A problem with experiments.toml or the command line; the message says where."""


Q_LOSSES = ("huber", "mse")  # the reward learner's (agents/learner.py)


@dataclass(frozen=True)
class TrainSettings:
    """Everything a learner of one domain needs (the merged domain layer). Each field
    declares its bound (safecli.bounds): the checks, the schema and the docs read it."""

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


@dataclass(frozen=True)
class RunSpec:
    """One (domain, algorithm, θ) cell with its fully merged settings; seeds come apart."""

    env: str
    algo: str
    theta: float | None  # None for unmasked algorithms
    train: TrainSettings
    algo_settings: AlgoSettings
    preset: str
    # The seeds the cell's settings were chosen on (experiments.toml's design_seeds): stored
    # with its runs for the reports, outside its identity and hash.
    design_seeds: tuple[int, ...] = ()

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


# Knobs added after runs were already stored (declared ``later``): they enter a hash only
# when set away from their default, so adding one does not invalidate finished runs.
LATER_FIELDS = later_fields(AlgoSettings)
LATER_TRAIN_FIELDS = later_fields(TrainSettings)


# Which AlgoSettings fields each algorithm reads (the blocks its row names in
# safecli/algorithms.py): only those enter its hash, so tuning Joint-DQN's λ does not
# invalidate finished Two-DQN runs.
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

    def train_settings(self, env: str, preset: str, algo: str | None = None) -> TrainSettings:
        """The training settings of domain ``env`` in ``preset``; with ``algo``, those of
        that algorithm's cells: the training keys of its tables (and of the algorithm its
        layers start from) on top of the domain layer of the same level, so
        ``[defaults]`` → ``[domains.D]`` → ``[algos.A]`` → ``[domains.D.algos.A]`` →
        ``[presets.P.defaults]`` → ``[presets.P.domains.D]`` → ``[presets.P.algos.A]`` →
        ``[presets.P.domains.D.algos.A]``. An algorithm without such keys gets exactly
        the domain's settings."""
        p = self._preset(preset)
        p_domain = p.get("domains", {}).get(env, {})
        own_file = [_train_keys(t) for t in self._algo_tables(env, algo, preset, presets=False)]
        own_preset = [_train_keys(t) for t in self._algo_tables(env, algo, preset, files=False)]
        if algo is not None and not any(own_file + own_preset):
            return self.train_settings(env, preset)
        if any("options" in t for t in own_file + own_preset):
            # Every algorithm of a domain meets the same simulator, or seeds do not pair.
            raise ConfigError(
                f"{self.path}: [domains.{env}.algos.{algo}] (preset {preset}): options are "
                f"the domain's simulator, the same for every algorithm: set them in "
                f"[domains.{env}]"
            )
        layers = [
            self.defaults,
            _without(self.domains.get(env, {}), "algos"),
            *own_file,
            _without(p.get("defaults", {}), DESIGN_SEEDS),
            _without(p_domain, "algos", DESIGN_SEEDS),
            *own_preset,
        ]
        merged: dict[str, Any] = {}
        for layer in layers:
            for k, v in layer.items():
                if k == "options":
                    merged["options"] = {**merged.get("options", {}), **v}
                else:
                    merged[k] = v
        table = f"domains.{env}" if algo is None else f"domains.{env}.algos.{algo}"
        where = f"{self.path}: [{table}] (preset {preset})"
        settings = _build(TrainSettings, merged, where)
        settings.validate(where)
        _check_options(env, settings.options, where)
        return settings

    def algo_settings(self, env: str, algo: str, preset: str) -> AlgoSettings:
        merged = {}
        for table in self._algo_tables(env, algo, preset, by_level=False):
            merged.update(_without(table, DESIGN_SEEDS, *TRAIN_KEYS))
        where = f"{self.path}: [algos.{algo}] (domain {env}, preset {preset})"
        settings = _build(AlgoSettings, merged, where)
        settings.validate(where)
        return settings

    def design_seeds(self, env: str, algo: str, preset: str) -> tuple[int, ...]:
        """The seeds any setting of this cell's preset tables was chosen on (their
        ``design_seeds``, all layers together): never held out for this cell."""
        p = self._preset(preset)
        tables = [p.get("defaults", {}), p.get("domains", {}).get(env, {})]
        tables += self._algo_tables(env, algo, preset, files=False)
        return tuple(sorted({s for t in tables for s in seed_items(t.get(DESIGN_SEEDS, ()))}))

    def _algo_tables(
        self,
        env: str,
        algo: str | None,
        preset: str,
        *,
        files: bool = True,
        presets: bool = True,
        by_level: bool = True,
    ) -> list[dict[str, Any]]:
        """The tables of ``algo`` for domain ``env``, the least specific first: the
        algorithm its layers start from before its own, and (``by_level``) all the file's
        tables before all the preset's; without ``by_level``, each algorithm's four in
        turn (the knobs' order). None: no tables."""
        names = [n for n in (layers_from(algo), algo) if n is not None] if algo else []
        p = self._preset(preset)
        domain_algos = self.domains.get(env, {}).get("algos", {})
        p_algos = p.get("algos", {})
        p_domain_algos = p.get("domains", {}).get(env, {}).get("algos", {})
        levels = []
        for name in names:
            of_file = [self.algos.get(name, {}), domain_algos.get(name, {})] if files else []
            of_preset = [p_algos.get(name, {}), p_domain_algos.get(name, {})] if presets else []
            levels.append((of_file, of_preset))
        if by_level:
            return [t for f, _ in levels for t in f] + [t for _, q in levels for t in q]
        return [t for f, q in levels for t in (*f, *q)]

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


def _without(d: dict[str, Any], *keys: str) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k not in keys}


# The keys of an algorithm's table that are training settings (the rest are its knobs).
TRAIN_KEYS = tuple(f.name for f in fields(TrainSettings))


def _train_keys(table: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in table.items() if k in TRAIN_KEYS}


# A preset table's record of the seeds its settings were chosen on: metadata, never a
# setting (it enters no hash), read by the reports to say which seeds are held out.
DESIGN_SEEDS = "design_seeds"


def seed_items(items) -> list[int]:
    """``[0, 3, "5-9"]`` → 0, 3, 5, 6, 7, 8, 9 (the schema has checked the items' form)."""
    out: list[int] = []
    for item in items:
        if isinstance(item, str):
            first, last = (int(x) for x in item.split("-"))
            if last < first:
                raise ConfigError(f"design_seeds: range {item!r} runs backwards")
            out.extend(range(first, last + 1))
        else:
            out.append(int(item))
    return out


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
            value = tuple(normal_theta(v) if key == "thetas" else v for v in value)
        elif hints[key] is float or hints[key] == float | None:
            value = None if value is None else float(value) + 0.0  # -0.0 is 0.0
        kwargs[key] = value
    return cls(**kwargs)


def schema_spec():
    """What `safecli.config.schema` builds the file's pydantic model and JSON schema from."""
    from safecli.config.schema import SchemaSpec
    from safecli.domains.registry import DOMAINS

    return SchemaSpec(
        train=TrainSettings,
        algo=AlgoSettings,
        algorithms=algorithm_names(),
        domains=tuple(DOMAINS),
    )


def load_experiments(path: str | Path, overrides: list[str] | None = None) -> Experiments:
    """Parse and check the whole file (every layer of every preset), or raise ConfigError
    naming every problem found. ``overrides``: ``--set key=value`` items, applied to the
    file's tables before the checks (safecli.config.overrides)."""
    from safecli.config.overrides import apply_overrides
    from safecli.config.schema import one_line, problems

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
                try:  # the domain's training settings, then each algorithm's
                    exp.train_settings(env, pname, algo)
                except ConfigError as e:
                    merged.append(str(e).removeprefix(f"{where}: "))
                if algo is None:
                    continue
                try:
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
    return Path(__file__).resolve().parents[2] / "experiments.toml"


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
        for algo in algos:
            train = exp.train_settings(env, preset, algo)  # the domain's, or its own
            algo_settings = exp.algo_settings(env, algo, preset)
            check_rollouts(env, algo, train, algo_settings)  # bad input before any write
            # -0.0 and 0.0 are one θ: one cell, one hash
            cell_thetas = list(dict.fromkeys(map(normal_theta, thetas or train.thetas)))
            for t in cell_thetas if algo in masked_algorithms() else [None]:
                design = exp.design_seeds(env, algo, preset)
                specs.append(RunSpec(env, algo, t, train, algo_settings, preset, design))
    return specs
