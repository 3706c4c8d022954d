"""``safecli runs retry``: re-run chosen runs with exactly the settings they were made with.

A run's ``config_json`` is its identity (`RunSpec.identity`): the domain, algorithm, θ,
every training setting and the algorithm knobs it reads. That is enough to rebuild its
`RunSpec` whatever experiments.toml says today; the rebuilt spec must hash to the run's
own ``config_hash``, so a retry can only ever resume or redo that same run.
"""

from __future__ import annotations

import json

from safecli.config import AlgoSettings, RunSpec, TrainSettings
from safecli.store.manage import RunSelectionError


def spec_from_run(config_json: str, preset: str, config_hash: str) -> RunSpec:
    ident = json.loads(config_json)
    train = dict(ident["train"])
    train["hidden"] = tuple(train["hidden"])
    spec = RunSpec(
        ident["env"],
        ident["algo"],
        ident["theta"],
        TrainSettings(**train),
        AlgoSettings(**ident["algo_settings"]),
        preset,
    )
    if spec.config_hash != config_hash:
        raise RunSelectionError(
            f"run of {config_hash} was made by another safecli version; it cannot be retried"
        )
    return spec


def retry_groups(df) -> list[tuple[RunSpec, list[int]]]:
    """(spec, seeds) per configuration among the runs of ``df``."""
    out = []
    for config_hash, g in df.groupby("config_hash", sort=False):
        first = g.iloc[0]
        spec = spec_from_run(first["config_json"], first["preset"], config_hash)
        out.append((spec, sorted(int(s) for s in g["seed"])))
    return out
