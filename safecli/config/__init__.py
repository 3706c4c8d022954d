"""experiments.toml → frozen, validated settings; job expansion; the hash that names a run.

`settings` holds the settings dataclasses and their checks, `identity` a cell (`RunSpec`)
and what enters its hash, `experiments` the file's layers, loading and expansion into
cells, `overrides` ``--set KEY=VALUE``, and `schema` the file's pydantic shape and JSON
schema. The names below are imported from here.
"""

from safecli.config.experiments import (
    DESIGN_SEEDS,
    TRAIN_KEYS,
    Experiments,
    default_config_path,
    expand_runs,
    load_experiments,
    schema_spec,
    seed_items,
)
from safecli.config.identity import (
    LATER_FIELDS,
    LATER_TRAIN_FIELDS,
    RUN_FORMAT_VERSION,
    SWEEP_AXES,
    RunSpec,
    relevant_algo_settings,
    train_identity,
)
from safecli.config.settings import (
    Q_LOSSES,
    AlgoSettings,
    ConfigError,
    TrainSettings,
    check_bounds,
    check_rollouts,
    check_theta,
    stage1_budget,
)

__all__ = [
    "DESIGN_SEEDS",
    "LATER_FIELDS",
    "LATER_TRAIN_FIELDS",
    "Q_LOSSES",
    "RUN_FORMAT_VERSION",
    "SWEEP_AXES",
    "TRAIN_KEYS",
    "AlgoSettings",
    "ConfigError",
    "Experiments",
    "RunSpec",
    "TrainSettings",
    "check_bounds",
    "check_rollouts",
    "check_theta",
    "default_config_path",
    "expand_runs",
    "load_experiments",
    "relevant_algo_settings",
    "schema_spec",
    "seed_items",
    "stage1_budget",
    "train_identity",
]
