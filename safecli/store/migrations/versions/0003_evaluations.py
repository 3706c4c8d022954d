"""The evaluations table: re-evaluations of kept policies (``safecli evaluate``).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15

A new table only: a safecli at this revision still reads a database at 0002.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None
READ_COMPATIBLE = True


def upgrade() -> None:
    op.create_table(
        "evaluations",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column(
            "run_id",
            sa.Integer,
            sa.ForeignKey("runs.id", ondelete="CASCADE"),
            nullable=False,
            index=True,
        ),
        sa.Column("theta", sa.Float, nullable=True),
        sa.Column("eval_seed", sa.Integer, nullable=False),
        sa.Column("created_at", sa.DateTime, nullable=False),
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
    )
    op.execute("UPDATE schema_info SET value = '3' WHERE key = 'schema_version'")
