"""``safecli runs list | retry | rm``: look at, re-run and remove individual runs.

Removing a run removes everything it left: its runs row, metric points, arrays,
re-evaluations, its kept policy file and resumable checkpoints holding only removed seeds.
A run that is being trained right now (running, heartbeat fresh) is never removed.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from safecli.core.layout import NETWORKS, checkpoints_of, manifest_path, policy_path
from safecli.store.queries import runs_frame
from safecli.store.schema import Evaluation, Metric, Run, RunArray

STATUSES = ("pending", "running", "interrupted", "finished", "failed")


class RunSelectionError(ValueError):
    """Run ids that do not exist, or runs that cannot be touched; fit for one line."""


def list_runs(engine, statuses: list[str] | None = None) -> pd.DataFrame:
    """Every run, oldest first, with its shown status (``interrupted`` included)."""
    df = runs_frame(engine)
    if df.empty:
        return df
    if statuses:
        df = df[df["status"].isin(statuses)]
    return df.sort_values("run_id").reset_index(drop=True)


def select_runs(engine, run_ids: list[int]) -> pd.DataFrame:
    df = runs_frame(engine, with_config=True)
    found = set() if df.empty else set(df["run_id"])
    missing = [i for i in run_ids if i not in found]
    if missing:
        raise RunSelectionError(f"no run(s) {', '.join(map(str, missing))} in this database")
    return df[df["run_id"].isin(run_ids)].sort_values("run_id")


def refuse_live(df: pd.DataFrame, verb: str) -> None:
    live = df[df["status"] == "running"]  # runs_frame shows dead workers as "interrupted"
    if not live.empty:
        ids = ", ".join(str(i) for i in live["run_id"])
        raise RunSelectionError(f"cannot {verb} run(s) {ids}: being trained right now")


def remove_runs(engine, df: pd.DataFrame, results_dir: Path) -> list[Path]:
    """Delete the runs of ``df`` with their rows and files; return the files removed."""
    ids = [int(i) for i in df["run_id"]]
    with Session(engine) as s, s.begin():
        for table in (Metric, RunArray, Evaluation):
            s.execute(delete(table).where(table.run_id.in_(ids)))
        s.execute(delete(Run).where(Run.id.in_(ids)))
    removed = []
    for run_id in ids:
        for network in NETWORKS:  # the last iterate's file and the best checkpoint's
            path = policy_path(results_dir, run_id, network)
            for kept in (path, manifest_path(path)):  # the file and its manifest
                if kept.exists():
                    kept.unlink()
                    removed.append(kept)
    removed += _remove_checkpoints(engine, df, results_dir)
    return removed


def _remove_checkpoints(engine, df: pd.DataFrame, results_dir: Path) -> list[Path]:
    """Checkpoints are per (config, seed batch): drop those whose seeds are all gone."""
    removed = []
    for config_hash in df["config_hash"].unique():
        with Session(engine) as s:
            left = set(s.execute(select(Run.seed).where(Run.config_hash == config_hash)).scalars())
        for path, seeds in checkpoints_of(results_dir, config_hash).items():
            if not seeds & left:
                path.unlink()
                removed.append(path)
    return removed
