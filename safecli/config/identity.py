"""`RunSpec`, one cell of a command, and its `config_hash`: what enters a run's identity.

Only what changes the numbers a run produces enters it: not the sweep axes, not the knobs
an algorithm does not read, not a knob added later while it keeps its default. A change
here renames stored runs (tests/fixtures/config_hashes.json guards every hash).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Any

from safecli.algorithms import algo_fields, staged_algorithms
from safecli.config.settings import AlgoSettings, TrainSettings, stage1_budget
from safecli.core.bounds import later_fields

# Bumped when a change alters what a run computes, so old results are not mistaken for new.
RUN_FORMAT_VERSION = 1


@dataclass(frozen=True)
class RunSpec:
    """One (domain, algorithm, θ) cell with its fully merged settings; seeds come apart."""

    env: str
    algo: str
    theta: float | None  # None for unmasked algorithms
    train: TrainSettings
    algo_settings: AlgoSettings
    preset: str
    # The seeds the cell's settings were chosen on (experiments.toml's design_seeds): stored
    # with its runs for the reports, outside its identity and hash.
    design_seeds: tuple[int, ...] = ()

    @property
    def total_steps(self) -> int:
        """Env steps a run of this cell trains for, all stages together."""
        if self.algo in staged_algorithms():
            return stage1_budget(self.train, self.algo_settings) + self.train.train_steps
        return self.train.train_steps

    def identity(self) -> dict[str, Any]:
        """What defines the numbers a run produces (the preset's name and the sweep axes
        ``thetas``/``seeds``, which only say which runs to make, do not)."""
        return {
            "format": RUN_FORMAT_VERSION,
            "env": self.env,
            "algo": self.algo,
            "theta": self.theta,
            "train": train_identity(self.train),
            "algo_settings": relevant_algo_settings(self.algo, self.algo_settings),
        }

    @property
    def config_hash(self) -> str:
        blob = json.dumps(self.identity(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


# TrainSettings fields that choose which runs exist, not what one run computes.
SWEEP_AXES = ("thetas", "seeds")


def train_identity(train: TrainSettings) -> dict[str, Any]:
    """The training settings that enter a run's hash: all but the sweep axes, and the
    knobs added after runs were stored only where they are set away from their default."""
    default = TrainSettings()
    return {
        k: v
        for k, v in dataclasses.asdict(train).items()
        if k not in SWEEP_AXES and not (k in LATER_TRAIN_FIELDS and v == getattr(default, k))
    }


# Knobs added after runs were already stored (declared ``later``): they enter a hash only
# when set away from their default, so adding one does not invalidate finished runs.
LATER_FIELDS = later_fields(AlgoSettings)
LATER_TRAIN_FIELDS = later_fields(TrainSettings)


# Which AlgoSettings fields each algorithm reads (the blocks its row names in
# safecli/algorithms.py): only those enter its hash, so tuning Joint-DQN's λ does not
# invalidate finished Two-DQN runs.
def relevant_algo_settings(algo: str, settings: AlgoSettings) -> dict[str, Any]:
    default = AlgoSettings()
    return {
        k: getattr(settings, k)
        for k in algo_fields()[algo]
        if k not in LATER_FIELDS or getattr(settings, k) != getattr(default, k)
    }
