"""Where a job's time went (``runs.timing_json``), for `run --dry-run`'s estimates.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-22

One nullable text column: start-up, training-loop and evaluation seconds of the job that
last trained the run, and the work each did (env steps, evaluated episode steps). Rows
written before it hold NULL and are estimated from their wall time alone. No report reads
it, so a safecli at this revision still reads a database at 0005.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None
READ_COMPATIBLE = True


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("timing_json", sa.Text(), nullable=True))
    op.execute("UPDATE schema_info SET value = '6' WHERE key = 'schema_version'")
