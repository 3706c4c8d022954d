"""Baseline: the schema as it stood before migrations (schema_info version 1).

Revision ID: 0001
Revises:
Create Date: 2026-12-15

A database made before safecli used Alembic has these tables and no ``alembic_version``;
safecli treats it as being at this revision (see safecli.store.migrations).
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None
READ_COMPATIBLE = False


def upgrade() -> None:
    op.create_table(
        "schema_info",
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("value", sa.String(256), nullable=False),
    )
    op.create_table(
        "runs",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("config_hash", sa.String(32), nullable=False, index=True),
        sa.Column("seed", sa.Integer, nullable=False),
        sa.Column("env", sa.String(32), nullable=False, index=True),
        sa.Column("algo", sa.String(32), nullable=False, index=True),
        sa.Column("theta", sa.Float, nullable=True),
        sa.Column("preset", sa.String(64), nullable=False),
        sa.Column("config_json", sa.Text, nullable=False),
        sa.Column("status", sa.String(16), nullable=False, index=True),
        sa.Column("step", sa.Integer, nullable=False),
        sa.Column("total_steps", sa.Integer, nullable=False),
        sa.Column("owner", sa.String(128), nullable=True),
        sa.Column("heartbeat", sa.DateTime, nullable=True),
        sa.Column("created_at", sa.DateTime, nullable=False),
        sa.Column("started_at", sa.DateTime, nullable=True),
        sa.Column("finished_at", sa.DateTime, nullable=True),
        sa.Column("wall_seconds", sa.Float, nullable=True),
        sa.Column("git_commit", sa.String(64), nullable=True),
        sa.Column("git_dirty", sa.Boolean, nullable=True),
        sa.Column("versions_json", sa.Text, nullable=True),
        sa.Column("host", sa.String(128), nullable=True),
        sa.Column("error", sa.Text, nullable=True),
        sa.UniqueConstraint("config_hash", "seed", name="uq_run_identity"),
    )
    op.create_table(
        "metrics",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column(
            "run_id",
            sa.Integer,
            sa.ForeignKey("runs.id", ondelete="CASCADE"),
            nullable=False,
            index=True,
        ),
        sa.Column("step", sa.Integer, nullable=False),
        sa.Column("phase", sa.String(16), nullable=False),
        sa.Column("stage", sa.Integer, nullable=False),
        sa.Column("episodes", sa.Integer, nullable=False),
        sa.Column("goal", sa.Integer, nullable=False),
        sa.Column("unsafe", sa.Integer, nullable=False),
        sa.Column("timeout", sa.Integer, nullable=False),
        sa.Column("started_terminal", sa.Integer, nullable=False),
        sa.Column("return_mean", sa.Float, nullable=True),
        sa.Column("return_std", sa.Float, nullable=True),
        sa.Column("steps_mean", sa.Float, nullable=True),
        sa.Column("goal_steps_mean", sa.Float, nullable=True),
        sa.Column("mask_fallback_rate", sa.Float, nullable=True),
        sa.Column("mask_removed_mean", sa.Float, nullable=True),
        sa.Column("wall_seconds", sa.Float, nullable=False),
        sa.Column("extra_json", sa.Text, nullable=True),
        sa.UniqueConstraint("run_id", "phase", "step", name="uq_metric_point"),
    )
    op.create_table(
        "run_arrays",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column(
            "run_id",
            sa.Integer,
            sa.ForeignKey("runs.id", ondelete="CASCADE"),
            nullable=False,
            index=True,
        ),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("dtype", sa.String(16), nullable=False),
        sa.Column("shape_json", sa.String(128), nullable=False),
        sa.Column("data", sa.LargeBinary, nullable=False),
        sa.UniqueConstraint("run_id", "name", name="uq_run_array"),
    )
    op.bulk_insert(
        sa.table("schema_info", sa.column("key"), sa.column("value")),
        [{"key": "schema_version", "value": "1"}],
    )
