"""Ground truth by value iteration, per domain that has a model (loaded lazily)."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path
from typing import Any

from safecli.groundtruth.base import GroundTruth

SOLVERS = {
    "subhunt": "safecli.groundtruth.subhunt:load_or_solve_subhunt",
    "continuum": "safecli.groundtruth.continuum:load_or_solve_continuum",
    "urban": "safecli.groundtruth.urban:load_or_solve_urban",
}


def has_ground_truth(domain: str) -> bool:
    if domain not in SOLVERS:
        return False
    module = SOLVERS[domain].partition(":")[0]
    return importlib.util.find_spec(module) is not None


def is_solved(domain: str, cache_dir: str | Path) -> bool:
    """Is the default model's solution already cached (so loading it is quick)? True for
    a domain without a model: there is nothing to solve."""
    if not has_ground_truth(domain):
        return True
    module = importlib.import_module(SOLVERS[domain].partition(":")[0])
    return getattr(module, f"{domain}_cache_path")(cache_dir).exists()


def load_or_solve(domain: str, cache_dir: str | Path = "results", **params: Any) -> GroundTruth:
    """Solve the domain's model (or load the cached solution)."""
    if not has_ground_truth(domain):
        raise KeyError(f"no ground-truth model for domain {domain!r}")
    module, _, name = SOLVERS[domain].partition(":")
    return getattr(importlib.import_module(module), name)(cache_dir, **params)
