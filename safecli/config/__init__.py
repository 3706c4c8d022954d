"""experiments.toml → frozen, validated settings; job expansion; the hash that names a run.

`experiments` loads the file, `overrides` applies ``--set KEY=VALUE``, `schema` is the
file's pydantic shape and JSON schema. Import the names below from here.
"""

from safecli.config.experiments import (
    DESIGN_SEEDS,
    LATER_FIELDS,
    LATER_TRAIN_FIELDS,
    Q_LOSSES,
    RUN_FORMAT_VERSION,
    SWEEP_AXES,
    TRAIN_KEYS,
    AlgoSettings,
    ConfigError,
    Experiments,
    RunSpec,
    TrainSettings,
    check_bounds,
    check_rollouts,
    check_theta,
    default_config_path,
    expand_runs,
    load_experiments,
    relevant_algo_settings,
    schema_spec,
    seed_items,
    stage1_budget,
    train_identity,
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
