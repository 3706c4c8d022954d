"""Search spaces: which knobs a tuning study varies, and over which values.

A space is a TOML table ``[tune.space.NAME]``; each key is a knob (a field of
`TrainSettings` or `AlgoSettings`, the same names as in experiments.toml) and its value is
either a list of choices or a range table::

    [tune.space.shared]
    lr = { low = 1e-4, high = 3e-3, log = true }   # a range (float; int if both ends are)
    double_q = [false, true]                       # choices
    n_step = [1, 3]

    [tune.space.masked]
    extends = "shared"                             # every knob of "shared", then these
    safety_loss = ["squared", "cross-entropy"]

The built-in spaces (`BUILTIN_SPACES`) give every DQN-family method the same reward-learner
switches (``shared``) and the masked methods the same switches plus their P_safe knobs
(``masked``). A file given with ``--space-file`` adds its own spaces; they may extend the
built-in ones. Every problem — an unknown knob, a value of the wrong type or outside the
knob's allowed range, a range whose ends are reversed — is a `ConfigError` (one line).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safecli.algorithms import algo_fields
from safecli.config import AlgoSettings, ConfigError, TrainSettings
from safecli.validation import BadInput, read_config

# The reward learner's switches every DQN-family method has (the same knobs, the same values,
# for DQN and the masked methods alike), and the masked methods' P_safe switches on top.
BUILTIN_SPACES = """
[tune.space.shared]
lr = { low = 1e-4, high = 3e-3, log = true }
reward_scale = [0.01, 0.1, 1.0]
q_loss = ["huber", "mse"]
double_q = [false, true]
dueling = [false, true]
n_step = [1, 3, 5]
prioritized = [false, true]
deploy_best = [false, true]

[tune.space.masked]
extends = "shared"
safety_loss = ["squared", "cross-entropy"]
mask_bellman = [false, true]
safety_double_q = [false, true]
safety_n_step = [1, 5]
"""

# Knobs that choose which runs exist or are not a scalar: never searched.
NOT_SEARCHED = ("seeds", "thetas", "options", "hidden")
TRAIN_KNOBS = tuple(f.name for f in dataclasses.fields(TrainSettings) if f.name not in NOT_SEARCHED)
ALGO_KNOBS = tuple(f.name for f in dataclasses.fields(AlgoSettings))
RANGE_KEYS = {"low", "high", "log", "step"}


@dataclass(frozen=True)
class Choice:
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Range:
    low: float | int
    high: float | int
    log: bool = False
    step: float | int | None = None

    @property
    def is_int(self) -> bool:
        return all(isinstance(v, int) for v in (self.low, self.high))


@dataclass(frozen=True)
class SearchSpace:
    """A named space: knob → its choices or range, in the file's order."""

    name: str
    knobs: dict[str, Choice | Range]

    def describe(self) -> dict[str, Any]:
        """A plain, canonical form (the study's identity and ``--json``)."""
        out: dict[str, Any] = {}
        for knob, dom in self.knobs.items():
            if isinstance(dom, Choice):
                out[knob] = list(dom.values)
            else:
                out[knob] = {"low": dom.low, "high": dom.high, "log": dom.log, "step": dom.step}
        return out

    def check_for(self, algo: str) -> None:
        """Every knob must be one ``algo`` reads, so no trial is spent on a switch that
        cannot change its runs."""
        from safecli.algorithms import get_algorithm

        if not get_algorithm(algo).learns_network:
            raise ConfigError(f"{algo} has no network learner to tune")
        reads = set(algo_fields()[algo])
        for knob in self.knobs:
            if knob in ALGO_KNOBS and knob not in TRAIN_KNOBS and knob not in reads:
                raise ConfigError(f"space {self.name}: {algo} does not read the knob {knob!r}")


def load_space(name: str, file: Path | None = None) -> SearchSpace:
    """The space ``name`` from ``file`` (if given) or the built-in ones, fully checked."""
    tables = _spaces_of(tomllib.loads(BUILTIN_SPACES), "built-in spaces")
    if file is not None:
        try:
            raw = read_config(file)
        except BadInput as e:
            raise ConfigError(str(e)) from None
        tables = {**tables, **_spaces_of(raw, str(file))}
    if name not in tables:
        raise ConfigError(f"--space: unknown space {name!r} (known: {', '.join(sorted(tables))})")
    return SearchSpace(name, _resolve(name, tables, []))


def _spaces_of(raw: dict[str, Any], where: str) -> dict[str, dict[str, Any]]:
    unknown = sorted(set(raw) - {"tune"})
    if unknown:
        raise ConfigError(f"{where}: unknown table {unknown[0]!r} (spaces go in [tune.space.NAME])")
    tune = raw.get("tune", {})
    if set(tune) - {"space"} or not isinstance(tune.get("space", {}), dict):
        raise ConfigError(f"{where}: [tune] holds only [tune.space.NAME] tables")
    spaces = tune.get("space", {})
    for name, table in spaces.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: tune.space.{name} must be a table")
    return spaces


def _resolve(name: str, tables: dict[str, dict[str, Any]], chain: list[str]) -> dict:
    if name in chain:
        raise ConfigError(f"space {name}: 'extends' loops ({' → '.join([*chain, name])})")
    table = dict(tables[name])
    knobs: dict[str, Choice | Range] = {}
    parent = table.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str) or parent not in tables:
            raise ConfigError(f"space {name}: extends an unknown space {parent!r}")
        knobs.update(_resolve(parent, tables, [*chain, name]))
    for knob, value in table.items():
        knobs[knob] = _domain(name, knob, value)
    if not knobs:
        raise ConfigError(f"space {name}: no knobs to search")
    return knobs


def _domain(space: str, knob: str, value: Any) -> Choice | Range:
    where = f"space {space}: {knob}"
    if knob in NOT_SEARCHED:
        raise ConfigError(f"{where}: not a searchable knob (it chooses which runs exist)")
    if knob not in TRAIN_KNOBS and knob not in ALGO_KNOBS:
        raise ConfigError(f"{where}: unknown knob (known: {', '.join(TRAIN_KNOBS + ALGO_KNOBS)})")
    if isinstance(value, list):
        return _choices(where, knob, value)
    if isinstance(value, dict):
        return _range(where, knob, value)
    raise ConfigError(f"{where}: give a list of choices or a range {{ low = …, high = … }}")


def _choices(where: str, knob: str, values: list) -> Choice:
    if not values:
        raise ConfigError(f"{where}: an empty list of choices")
    if len({repr(v) for v in values}) != len(values):
        raise ConfigError(f"{where}: a choice is given twice")
    for v in values:
        _check_value(where, knob, v)
    if _kind(knob) is float:  # 1 and 1.0 must name the same run (its hash has the value)
        values = [None if v is None else float(v) for v in values]
    return Choice(tuple(values))


def _range(where: str, knob: str, table: dict) -> Range:
    extra = sorted(set(table) - RANGE_KEYS)
    if extra or not {"low", "high"} <= set(table):
        raise ConfigError(f"{where}: a range is {{ low, high, log = false, step }} (got {table})")
    low, high, log, step = table["low"], table["high"], table.get("log", False), table.get("step")
    kind = _kind(knob)
    if kind not in (int, float):
        raise ConfigError(f"{where}: a {kind.__name__} knob takes a list of choices, not a range")
    for v in (low, high, step):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise ConfigError(f"{where}: range ends and step must be numbers")
        if v is not None and not math.isfinite(v):
            raise ConfigError(f"{where}: range ends and step must be finite")
    if kind is int and not all(isinstance(v, int) for v in (low, high, step) if v is not None):
        raise ConfigError(f"{where}: an integer knob needs integer range ends")
    if not isinstance(log, bool):
        raise ConfigError(f"{where}: log must be true or false")
    if not low < high:
        raise ConfigError(f"{where}: low ({low}) must be below high ({high})")
    if log and (low <= 0 or step is not None):
        raise ConfigError(f"{where}: a log range needs low > 0 and no step")
    if step is not None and step <= 0:
        raise ConfigError(f"{where}: step must be > 0")
    for v in (low, high):
        _check_value(where, knob, v)
    if kind is float:  # an int range's ends stay ints; a float knob's become floats
        low, high = float(low), float(high)
        step = None if step is None else float(step)
    return Range(low, high, log, step)


def _kind(knob: str) -> type:
    for cls in (TrainSettings, AlgoSettings):
        hints = typing.get_type_hints(cls)
        if knob in hints:
            hint = hints[knob]
            return float if hint == float | None else hint
    raise ConfigError(f"unknown knob {knob!r}")


def _check_value(where: str, knob: str, value: Any) -> None:
    """One value of a knob: the right type, and accepted by the settings' own checks."""
    kind = _kind(knob)
    ok = (
        isinstance(value, bool)
        if kind is bool
        else isinstance(value, int | float) and not isinstance(value, bool)
        if kind is float
        else isinstance(value, kind) and not isinstance(value, bool)
    )
    if not ok:
        raise ConfigError(f"{where}: {value!r} is not a {kind.__name__}")
    cls = TrainSettings if knob in TRAIN_KNOBS else AlgoSettings
    try:
        base = cls(train_steps=10**9) if cls is TrainSettings else cls()
        dataclasses.replace(base, **{knob: value}).validate(where)
    except ConfigError as e:
        raise ConfigError(str(e).replace(f"{where}.{knob}", where)) from None


def apply(spec, params: dict[str, Any], where: str):
    """``spec`` (a `RunSpec`) with a trial's knob values, checked like the file's."""
    train = {k: v for k, v in params.items() if k in TRAIN_KNOBS}
    knobs = {k: v for k, v in params.items() if k not in TRAIN_KNOBS}
    new_train = dataclasses.replace(spec.train, **train)
    new_train.validate(where)
    new_algo = dataclasses.replace(spec.algo_settings, **knobs)
    new_algo.validate(where)
    return dataclasses.replace(spec, train=new_train, algo_settings=new_algo)
