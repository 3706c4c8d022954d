"""Where a job's time went (``runs.timing_json``), for `run --dry-run`'s estimates, and
the seeds a run's settings were chosen on (``runs.design_seeds_json``), for the reports.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-22

Two nullable text columns: start-up, training-loop and evaluation seconds of the job that
last trained the run, and the work each did (env steps, evaluated episode steps); and the
experiments file's ``design_seeds`` of the run's cell (a JSON list). Rows written before
hold NULL: their timing is unknown, and so is which of their seeds chose a setting (the
reports then show no held-out split for them). The reports read the new column only where
it exists, so a safecli at this revision still reads a database at 0005.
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
        batch.add_column(sa.Column("design_seeds_json", sa.Text(), nullable=True))
    op.execute("UPDATE schema_info SET value = '6' WHERE key = 'schema_version'")
