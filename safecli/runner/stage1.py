"""Two-DQN's stage 1, learned once and shared by every θ.

Stage 1 learns P_safe and does not depend on θ, so the first θ-run of a (domain, seeds)
saves its trainer at the end of stage 1 together with the stage-1 metric rows, and every
other θ-run of the same settings starts at stage 2 from that file, with those rows (its
numbers are the ones it would have computed itself: stage 1 never reads θ).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from safecli.agents.behaviour import needs_scout
from safecli.config import RunSpec, relevant_algo_settings, train_identity
from safecli.core import layout, numerics
from safecli.runner import checkpoints
from safecli.store import runs as store


def stage1_key(spec: RunSpec, seeds: list[int]) -> str:
    """Two-DQN's stage 1 depends on the domain, the training settings and the seeds only."""
    algo = relevant_algo_settings("two-dqn", spec.algo_settings)
    algo.pop("mask_bellman")  # stage-2 settings
    for k in ("mask_rule", "deploy_rule", "deploy_theta"):  # stage 2 / test time only
        algo.pop(k, None)  # (in the hash only away from their defaults)
    train = train_identity(spec.train)
    # Stage-2 settings that leave the saved state's shapes alone: stage 1 learns P_safe
    # from safe rewards only, and stage 2 empties the buffer that holds scaled rewards —
    # unless stage 1's scout learns from those rewards ("allowed-reward"), with the reward
    # learner's scale and n-step (not its double-Q or dueling head: the scout is plain).
    stage2_only = ["double_q", "deploy_best"]
    if not needs_scout(spec.algo_settings.stage1_behaviour):
        stage2_only += ["reward_scale", "n_step"]
    for k in stage2_only:
        train.pop(k, None)
    ident = {
        "env": spec.env,
        "train": train,
        "algo": algo,
        "seeds": seeds,
    }
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


def stage1_path(results_dir: str, spec: RunSpec, seeds: list[int]) -> Path:
    """One file per numerics mode: a stage 2 continues the stage 1 of its own mode (the
    reproducible mode keeps the plain name, which stage-1 files had before the modes)."""
    mode = numerics.applied() or numerics.resolve()
    suffix = "" if mode == "reproducible" else f"-{mode}"
    return layout.stage1_path(results_dir, f"{stage1_key(spec, seeds)}{suffix}")


def save(path: Path, state: dict, engine, ids: list[int]) -> None:
    """Keep the trainer at the end of stage 1 and the stage-1 metric rows of each seed."""
    rows = store.stage_rows(engine, ids, stage=1)
    checkpoints.save_atomic(path, {**state, "stage1_rows": rows})


def start_from(trainer, path: Path, engine, ids: list[int]) -> bool | None:
    """A θ-run of Two-DQN starts at stage 2 from the shared stage 1, with its rows: True if
    it did, None if the file did not fit (moved aside; rebuild the trainer)."""
    saved = checkpoints.load(path)
    loaded = checkpoints.load_into(trainer, saved, path, "stage1_rows")
    if not loaded:
        return loaded
    rows = []
    for run_id, seed_rows in zip(ids, saved["stage1_rows"], strict=True):
        rows.extend({**r, "run_id": run_id} for r in seed_rows)
    store.upsert_metrics(engine, rows)
    return True
