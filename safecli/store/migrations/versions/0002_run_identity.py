"""Run identity without the sweep axes: re-key every run.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15

A run's hash used to cover all of TrainSettings, including ``thetas`` and ``seeds``, which
only say which runs to make: adding a θ or raising ``seeds`` re-keyed (and retrained)
every run of a domain. This recomputes each run's ``config_hash`` from its stored
``config_json`` without those two keys — the rule `safecli.config.RunSpec.identity` now
follows — and drops them from ``config_json``. Runs that become the same (config, seed)
were the same computation under two sweep settings: the finished one (else the oldest)
is kept, the others and their rows are removed. Data only; no table changes, so a safecli
at this revision still reads a database at 0001.
"""

from __future__ import annotations

import hashlib
import json

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None
READ_COMPATIBLE = True

SWEEP_AXES = ("thetas", "seeds")


def rekeyed(config_json: str) -> tuple[str, str]:
    """(new config_hash, new config_json) of a stored identity (frozen here on purpose:
    a migration must not change when safecli's code does)."""
    ident = json.loads(config_json)
    ident["train"] = {k: v for k, v in ident.get("train", {}).items() if k not in SWEEP_AXES}
    blob = json.dumps(ident, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16], blob


def upgrade() -> None:
    conn = op.get_bind()
    runs = conn.execute(
        sa.text("SELECT id, seed, status, config_json FROM runs ORDER BY id")
    ).fetchall()
    keep: dict[tuple[str, int], tuple[int, bool]] = {}
    new = {}
    drop = []
    for run_id, seed, status, config_json in runs:
        h, blob = rekeyed(config_json)
        new[run_id] = (h, blob)
        finished = status == "finished"
        key = (h, seed)
        if key not in keep:
            keep[key] = (run_id, finished)
        elif finished and not keep[key][1]:
            drop.append(keep[key][0])
            keep[key] = (run_id, finished)
        else:
            drop.append(run_id)
    for run_id in drop:
        for table in ("metrics", "run_arrays"):
            conn.execute(sa.text(f"DELETE FROM {table} WHERE run_id = :r"), {"r": run_id})
        conn.execute(sa.text("DELETE FROM runs WHERE id = :r"), {"r": run_id})
    # Two passes through a unique placeholder, so no intermediate state breaks
    # uq_run_identity while hashes swap between rows.
    kept = [run_id for run_id, _ in keep.values()]
    for run_id in kept:
        conn.execute(
            sa.text("UPDATE runs SET config_hash = :h WHERE id = :r"),
            {"h": f"~{run_id}", "r": run_id},
        )
    for run_id in kept:
        h, blob = new[run_id]
        conn.execute(
            sa.text("UPDATE runs SET config_hash = :h, config_json = :j WHERE id = :r"),
            {"h": h, "j": blob, "r": run_id},
        )
    conn.execute(sa.text("UPDATE schema_info SET value = '2' WHERE key = 'schema_version'"))
