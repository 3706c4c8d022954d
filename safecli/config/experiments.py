"""experiments.toml loaded: its layers merged into settings, checked, and expanded into cells.

Layers (later wins): ``[defaults]`` → ``[domains.D]`` → ``[presets.P.defaults]`` →
``[presets.P.domains.D]``; algorithm knobs: ``[algos.A]`` → ``[domains.D.algos.A]`` →
``[presets.P.algos.A]`` → ``[presets.P.domains.D.algos.A]`` (a preset's knobs win over a
domain's, so a budget preset like ``quick`` is quick on every domain). An algorithm's
tables may also hold training settings, for that algorithm only: each wins over the
domain layer of its own level (the file's, or the preset's), and a preset's layers still
win over the file's (`Experiments.train_settings`). Every table is checked against the
fields of the settings dataclasses (safecli.config.settings) through pydantic
(safecli.config.schema): an unknown key, a value of the wrong type or out of range raises
`ConfigError` naming every such problem of the file, each with its table; ``--set``
overrides (safecli.config.overrides) are checked the same way.
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from safecli.algorithms import algorithm_names, layers_from, masked_algorithms
from safecli.config.identity import RunSpec
from safecli.config.settings import AlgoSettings, ConfigError, TrainSettings, check_rollouts
from safecli.core.bounds import normal_theta
from safecli.validation import BadInput, finite, read_config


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
