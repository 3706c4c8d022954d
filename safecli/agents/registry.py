"""Algorithm names → trainer classes and descriptions, read live from the algorithm table
(safecli/algorithms.py), for callers that index by name."""

from __future__ import annotations

from collections.abc import Mapping

from safecli.algorithms import ALGORITHMS
from safecli.tables import Column

TRAINERS: Mapping[str, type] = Column(ALGORITHMS, lambda spec: spec.trainer_cls)
ALGO_INFO: Mapping[str, str] = Column(ALGORITHMS, lambda spec: spec.description)
