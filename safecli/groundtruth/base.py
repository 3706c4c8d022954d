"""What every ground-truth solution offers, and its on-disk cache.

A solution answers, for simulator states (the ``state`` dict of a `BatchedSim`), the
exact or interpolated ``P_safe(s, a)`` and, where solved, the reward ``Q(s, a)``. Solutions
are cached under ``<cache_dir>/groundtruth/`` keyed by a hash of the model parameters,
so a second call loads instead of solving.
"""

from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np


def model_hash(params: dict[str, Any]) -> str:
    """Stable short hash of the parameters that define a model (and so its solution)."""
    blob = json.dumps(params, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def cache_file(cache_dir: str | Path, domain: str, params: dict[str, Any]) -> Path:
    return Path(cache_dir) / "groundtruth" / f"{domain}-{model_hash(params)}.npz"


def save_arrays(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Write atomically: a crash mid-write never leaves a half file under the final name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, __meta__=np.array(json.dumps(meta)), **arrays)
    tmp.replace(path)


def load_arrays(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "__meta__"}
        meta = json.loads(str(z["__meta__"]))
    return arrays, meta


class GroundTruth(ABC):
    """A solved model of one domain."""

    domain: str
    n_actions: int

    @abstractmethod
    def p_safe(self, state: dict[str, np.ndarray]) -> np.ndarray:
        """float[n, A]: P(reach a goal before an unsafe state | s, a, then act safest)."""

    def q(self, state: dict[str, np.ndarray]) -> np.ndarray:
        """float[n, A]: optimal reward Q-values, where the reward MDP was solved."""
        raise NotImplementedError(f"{self.domain}: no reward solution")

    @abstractmethod
    def summary(self) -> dict[str, Any]:
        """Figures for ``safecli groundtruth``: at least ``optimal_return`` (None where the
        reward MDP is not solved), ``mean_start_p_safe``, ``share_below_099``,
        ``solve_seconds``."""
