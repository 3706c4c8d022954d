"""The runner's contract with a trainer: what `runner/job.py` (and `runner/best.py`,
`runner/policies.py`) call on the class an algorithm's row names.

A trainer trains the seeds of one (domain, algorithm, θ) together, row ``i`` of every
stacked array being seed ``i``. The runner never looks further in, except for the
networks a kept policy or a report array reads (``q``, and ``p`` where it learns P_safe).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np


class StageInfo(Protocol):
    number: int  # 1, or 1 and 2 for Two-DQN
    steps: int  # its budget of env steps


@runtime_checkable
class Trainer(Protocol):
    gamma: float  # the domain's discount, for the evaluation's discounted return
    global_step: int  # env steps done, all stages together

    def __init__(
        self,
        domain: Any,
        train: Any,
        algo: Any,
        theta: float | None,
        seeds: Sequence[int],
        *,
        mask_source: Any = None,
    ) -> None: ...

    def stages(self) -> Sequence[StageInfo]: ...

    def train(self, on_checkpoint: Callable[[Any], None]) -> None:
        """Run to the end of the budget, calling ``on_checkpoint(Checkpoint)`` at each
        checkpoint (the runner writes rows and the resumable state there)."""

    def deployed_policy(
        self, seed_index: int, obs: np.ndarray, state: dict
    ) -> tuple[np.ndarray, dict]: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


CONTRACT = ("stages", "train", "deployed_policy", "state_dict", "load_state_dict")
