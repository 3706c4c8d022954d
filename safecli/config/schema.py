"""The shape of experiments.toml as pydantic models, built from the settings dataclasses.

Every table of the file — ``[defaults]``, ``[domains.D]``, ``[algos.A]``,
``[presets.P.…]`` — is a partial layer of `TrainSettings` or, for an algorithm's tables,
of `AlgoSettings` and `TrainSettings` together (a training key there is that algorithm's
own): the same fields, each optional, with its type and the bound its field declares
(safecli.core.bounds). Validating the raw file against `file_model()` finds every problem at
once and names the table it really is in (not the merged layer it ends up in); `problems`
and `one_line` turn pydantic's errors into one line, each bound said in the words of
`Bound.message`. The same models give the JSON schema editors use to complete the file
(`json_schema`, committed as ``experiments.schema.json``). Validation only checks: the raw
values are what the dataclasses are built from, so run identities do not change.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

from safecli.core.bounds import Bound, bound_of, bounds

STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
DESIGN_SEEDS_TYPE = Annotated[
    list[Annotated[int, Field(ge=0, le=2**32 - 1)] | Annotated[str, Field(pattern=r"^\d+-\d+$")]],
    Field(min_length=1, max_length=1000),
]
DESIGN_SEEDS_HELP = (
    "The seeds this table's settings were chosen on, as seeds and 'first-last' ranges: "
    "never called held-out for its cells (metadata, not a setting: it enters no "
    "configuration hash)."
)


@dataclasses.dataclass(frozen=True)
class SchemaSpec:
    """What the file's model is built from, handed in by `safecli.config` (which imports
    this module, not the other way round): its two settings dataclasses, whose fields
    declare their bounds (safecli.core.bounds), and the algorithm and domain names as they are
    now."""

    train: type
    algo: type
    algorithms: tuple[str, ...]
    domains: tuple[str, ...]

    def bounds(self) -> dict[str, Bound]:
        return {**bounds(self.train), **bounds(self.algo)}


def _field_type(annotation: Any, bound: Bound) -> Any:
    """A dataclass field's annotation as the file writes it (lists, not tuples), with its
    declared bound."""
    if bound.choices is not None:
        return Literal[tuple(bound.choices)]
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        annotation = next(a for a in args if a is not type(None))  # TOML has no null
        args = typing.get_args(annotation)
    if typing.get_origin(annotation) is tuple:
        item = Annotated[args[0], Field(**(bound.items or Bound()).pydantic())]
        length = {"min_length": bound.min_items} if bound.min_items else {}
        if bound.max_items is not None:
            length["max_length"] = bound.max_items
        return Annotated[list[item], Field(**length)]
    if bound.pydantic():
        return Annotated[annotation, Field(**bound.pydantic())]
    return annotation


def layer_model(cls: type | tuple[type, ...], title: str, **extra: Any) -> type[BaseModel]:
    """A partial layer of dataclass ``cls`` (or of several, their fields in turn): every
    field optional, its default shown."""
    classes = cls if isinstance(cls, tuple) else (cls,)
    hints = {k: v for c in classes for k, v in typing.get_type_hints(c).items()}
    fields: dict[str, Any] = {}
    for f in (f for c in classes for f in dataclasses.fields(c)):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        shown = list(default) if isinstance(default, tuple) else default
        extra_schema = {} if shown is None else {"default": shown}
        fields[f.name] = (
            _field_type(hints[f.name], bound_of(f)),
            Field(None, json_schema_extra=extra_schema),
        )
    return create_model(title, __config__=STRICT, **fields, **extra)


def _named_table(title: str, names: typing.Iterable[str], model: type[BaseModel]):
    """A table whose keys are known names (domains, algorithms), each a ``model``."""
    fields = {n.replace("-", "_"): (model, Field(None, alias=n)) for n in names}
    return create_model(title, __config__=STRICT, **fields)


@functools.cache
def file_model(spec: SchemaSpec) -> type[BaseModel]:
    """The file's model for ``spec`` (a row added to the algorithm table at run time — a
    plugin, a test's toy algorithm — makes a new spec, so a model that knows it)."""
    train = layer_model(spec.train, "TrainLayer")
    # An algorithm's tables hold its knobs and may override the domain's training settings.
    algo = layer_model((spec.algo, spec.train), "AlgoLayer")
    algos = _named_table("Algorithms", spec.algorithms, algo)
    domain = layer_model(spec.train, "DomainLayer", algos=(algos, None))
    domains = _named_table("Domains", spec.domains, domain)
    # A preset's tables may record the seeds their settings were chosen on.
    design = {"design_seeds": (DESIGN_SEEDS_TYPE, Field(None, description=DESIGN_SEEDS_HELP))}
    p_train = layer_model(spec.train, "PresetTrainLayer", **design)
    p_algos = _named_table(
        "PresetAlgorithms",
        spec.algorithms,
        layer_model((spec.algo, spec.train), "PresetAlgoLayer", **design),
    )
    p_domain = layer_model(spec.train, "PresetDomainLayer", algos=(p_algos, None), **design)
    p_domains = _named_table("PresetDomains", spec.domains, p_domain)
    preset = create_model(
        "Preset",
        __config__=STRICT,
        description=(str, None),
        defaults=(p_train, None),
        domains=(p_domains, None),
        algos=(p_algos, None),
    )
    return create_model(
        "ExperimentsFile",
        __config__=STRICT,
        defaults=(train, None),
        domains=(domains, None),
        algos=(algos, None),
        presets=(Annotated[dict[str, preset], Field(min_length=1)], ...),
    )


def json_schema(spec: SchemaSpec) -> dict[str, Any]:
    schema = file_model(spec).model_json_schema(by_alias=True)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "safecli experiments.toml",
        "description": "Per-domain, per-algorithm and per-preset settings of safecli "
        "(generated by `safecli config schema`).",
        **{k: v for k, v in schema.items() if k != "title"},
    }


# ---- errors -------------------------------------------------------------------------------
_EXPECTED = {
    "int_type": "an integer",
    "float_type": "a number",
    "bool_type": "true or false",
    "string_type": "a string",
    "list_type": "a list",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
}
_RANGE_ERRORS = (
    "greater_than",
    "greater_than_equal",
    "less_than",
    "less_than_equal",
    "finite_number",
    "literal_error",
    "too_short",
    "too_long",
)
_BOUNDS = {
    "greater_than": (">", "gt"),
    "greater_than_equal": (">=", "ge"),
    "less_than": ("<", "lt"),
    "less_than_equal": ("<=", "le"),
}


def _split(loc: tuple, raw: dict) -> tuple[str, str]:
    """(table, key) of an error location: tables are the leading parts that are tables in
    the file; the rest is the key (``hidden[0]`` for a list item)."""
    node, table = raw, []
    parts = list(loc)
    while len(parts) > 1 and isinstance(node, dict) and isinstance(node.get(parts[0]), dict):
        node = node[parts[0]]
        table.append(str(parts.pop(0)))
    key = str(parts[0]) + "".join(f"[{p}]" for p in parts[1:])
    return ".".join(table), key


def _message(err: dict, raw: dict, declared: dict[str, Bound]) -> str:
    table, key = _split(err["loc"], raw)
    name = key.split("[")[0]
    where = f"[{table}] {key}" if table else key
    kind, value = err["type"], err.get("input")
    if kind == "extra_forbidden":
        parent = table.rsplit(".", 1)[-1] if table else ""
        if parent == "domains":
            return f"[{table}.{key}]: unknown domain"
        if parent == "algos":
            return f"[{table}.{key}]: unknown algorithm"
        if not table:
            return f"unknown top-level table [{key}]"
        return f"[{table}]: unknown key {key!r}"
    if kind == "missing":
        return f"no [{key}.*] table"
    bound = declared.get(name)
    if bound is not None and kind in _RANGE_ERRORS:
        target = (bound.items or Bound()) if "[" in key else bound
        said = target.message(where, value)
        if said:
            return said  # the declared bound in words, as every other check says it
    if kind in _BOUNDS:
        op, ctx_key = _BOUNDS[kind]
        return f"{where} must be {op} {err['ctx'][ctx_key]}, got {value}"
    if kind == "finite_number":
        return f"{where} must be a finite number, got {value}"
    if kind == "too_short":
        if table and not name:
            return f"{where} must not be empty"
        return f"{where} must be a non-empty list"
    if kind in _EXPECTED:
        return f"{where} has the wrong type: expected {_EXPECTED[kind]}, got {value!r}"
    return f"{where}: {err['msg']}"


def problems(raw: dict, spec: SchemaSpec) -> list[str]:
    """Every problem of a parsed file, one short sentence each (empty when it is fine)."""
    try:
        file_model(spec).model_validate(raw)
    except ValidationError as e:
        return list(dict.fromkeys(_message(err, raw, spec.bounds()) for err in e.errors()))
    return []


def one_line(path: str, found: list[str]) -> str:
    """All of a file's problems in one line (the bad-input rule: one line on stderr)."""
    if len(found) == 1:
        return f"{path}: {found[0]}"
    return f"{path}: {len(found)} problems: " + "; ".join(found)
