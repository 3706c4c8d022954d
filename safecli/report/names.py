"""Display names: one per algorithm, its table row's ``label`` (safecli/algorithms.py), and
one per domain, its registry row's ``title`` (safecli/domains/registry.py), in every table
a reader sees as in every figure. Machine-readable outputs (JSON, CSV) keep the keys."""

from __future__ import annotations

import re

from safecli.algorithms import ALGORITHMS
from safecli.domains.registry import DOMAINS


def label(algo: str) -> str:
    """An algorithm's display name (the key itself for one the table does not know)."""
    spec = ALGORITHMS.get(algo)
    return spec.label if spec is not None else algo


def domain_title(env: str) -> str:
    """A domain's display name (the key itself for one the registry does not know: stored
    runs of a removed domain)."""
    spec = DOMAINS.get(env)
    return spec.title if spec is not None else env


def name_algorithms(text: str) -> str:
    """``text`` with every algorithm key written as a whole word ("two-dqn < dqn")
    replaced by its display name ("Two-DQN < DQN")."""
    keys = sorted(ALGORITHMS, key=len, reverse=True)  # two-dqn before dqn
    pattern = re.compile(r"(?<![\w-])(" + "|".join(map(re.escape, keys)) + r")(?![\w-])")
    return pattern.sub(lambda m: label(m.group(1)), text)
