"""``--set KEY=VALUE``: edits of experiments.toml given on the command line.

KEY is the dotted path of a key in the file (``domains.urban.lr``,
``defaults.train_steps``, ``presets.quick.algos.two-dqn.stage1_steps``); VALUE is read as
a TOML value (``5e-4``, ``true``, ``[64, 64]``, ``"x"``), or as a bare string when it is
not one (``allowed-progress``). Each edit is written into the parsed file before it is
validated, so an override is checked exactly like the file (unknown key, wrong type,
out of range) and enters the run identity like any other setting: a changed value gives
another configuration hash, a value equal to the file's the same one.
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

from safecli.validation import BadInput


def parse_override(item: str) -> tuple[list[str], Any]:
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise BadInput(f"--set {item!r}: expected KEY=VALUE, e.g. domains.urban.lr=5e-4")
    parts = key.split(".")
    if any(not p.strip() for p in parts):
        raise BadInput(f"--set {item!r}: empty part in the key {key!r}")
    text = text.strip()
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text  # a bare word: a string
    return [p.strip() for p in parts], value


def apply_overrides(raw: dict[str, Any], items: list[str]) -> tuple[dict[str, Any], str]:
    """The file with the edits applied, and the text naming them for error messages."""
    if not items:
        return raw, ""
    out = copy.deepcopy(raw)
    for item in items:
        parts, value = parse_override(item)
        node = out
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                table = ".".join(parts[: depth + 1])
                raise BadInput(f"--set {item}: {table} is a value, not a table")
            node = child
        node[parts[-1]] = value
    return out, f" (with --set {', '.join(items)})"
