"""`safecli sweep ENV --param KNOB --values a,b,c`: the runs of a one-knob sweep.

A knob is ``theta``, a training setting (a field of `TrainSettings`) or an algorithm
knob (a field of `AlgoSettings`). Every algorithm asked for that reads the knob gets one
cell per value; one that does not read it (DQN in a ``penalty`` sweep) runs once at its
own settings, as the reference. The values enter each run's identity like any other
setting, so a sweep shares finished runs with `run` wherever a value equals the config's.
``sweep-theta`` is the case ``--param theta``.
"""

from __future__ import annotations

import dataclasses
import typing

from safecli.algorithms import algo_fields, learns_network, masked_algorithms
from safecli.config.experiments import Experiments, expand_runs
from safecli.config.identity import SWEEP_AXES, RunSpec
from safecli.config.settings import AlgoSettings, ConfigError, TrainSettings, check_theta
from safecli.core.bounds import bounds

_NOT_SWEPT = (*SWEEP_AXES, "options", "hidden")  # which runs exist, or not a scalar


def knob_names() -> list[str]:
    train = [f.name for f in dataclasses.fields(TrainSettings) if f.name not in _NOT_SWEPT]
    return ["theta", *train, *(f.name for f in dataclasses.fields(AlgoSettings))]


def parse_values(param: str, texts: list[str]) -> list:
    """``--values`` (comma-separated, repeatable) as the knob's type; one clear error."""
    if param not in knob_names():
        raise ConfigError(f"--param: unknown knob {param!r} (known: {', '.join(knob_names())})")
    items = [v.strip() for t in texts for v in t.split(",") if v.strip()]
    if not items:
        raise ConfigError("--values: give at least one value")
    if len(set(items)) != len(items):
        raise ConfigError("--values: a value is given twice")
    kind = _kind(param)
    out = []
    for v in items:
        try:
            if kind is bool:
                if v.lower() not in ("true", "false"):
                    raise ValueError
                out.append(v.lower() == "true")
            else:
                out.append(kind(v))
        except ValueError:
            raise ConfigError(f"--values: {v!r} is not a {kind.__name__} ({param})") from None
    if param == "theta":
        return [check_theta(v, "--values") for v in out]
    bound = {**bounds(TrainSettings), **bounds(AlgoSettings)}[param]
    for v in out:
        found = bound.message(f"--values: {param}", v)  # its one declared bound
        if found:
            raise ConfigError(found)
    return out


def _kind(param: str) -> type:
    if param == "theta":
        return float
    for cls in (TrainSettings, AlgoSettings):
        hints = typing.get_type_hints(cls)
        if param in hints:
            hint = hints[param]
            return float if hint == float | None else hint
    raise ConfigError(f"--param: unknown knob {param!r}")


def reads(algo: str, param: str) -> bool:
    """Does ``algo``'s run depend on the knob?"""
    if param == "theta":
        return algo in masked_algorithms()
    if param in algo_fields().get(algo, ()):
        return True
    return param in {f.name for f in dataclasses.fields(TrainSettings)} and learns_network(algo)


def value_of(spec: RunSpec, param: str):
    """The knob's value in one cell."""
    if param == "theta":
        return spec.theta
    if param in {f.name for f in dataclasses.fields(TrainSettings)}:
        return getattr(spec.train, param)
    return getattr(spec.algo_settings, param)


def sweep_specs(
    exp: Experiments, pairs: list[tuple[str, list[str]]], preset: str, param: str, values: list
) -> list[RunSpec]:
    """Every cell of the sweep, each once (a non-reading algorithm: its config's cell)."""
    if not any(reads(a, param) for a, _ in pairs):
        raise ConfigError(f"--param {param}: none of the algorithms asked for reads it")
    specs: dict[str, RunSpec] = {}
    for algo, envs in pairs:
        if param == "theta":
            cells = expand_runs(exp, envs, [algo], preset, values if reads(algo, param) else None)
        elif not reads(algo, param):
            cells = expand_runs(exp, envs, [algo], preset)
        else:
            cells = [
                _with(s, param, v) for s in expand_runs(exp, envs, [algo], preset) for v in values
            ]
        for s in cells:
            specs.setdefault(f"{s.config_hash}", s)
    return list(specs.values())


def _with(spec: RunSpec, param: str, value) -> RunSpec:
    where = f"--param {param} = {value!r} ({spec.env}/{spec.algo})"
    if param in {f.name for f in dataclasses.fields(TrainSettings)}:
        train = dataclasses.replace(spec.train, **{param: value})
        train.validate(where)
        return dataclasses.replace(spec, train=train)
    algo = dataclasses.replace(spec.algo_settings, **{param: value})
    algo.validate(where)
    return dataclasses.replace(spec, algo_settings=algo)
