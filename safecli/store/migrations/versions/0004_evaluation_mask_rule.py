"""The mask rule of a re-evaluation (``safecli evaluate --mask-rule``).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15

One nullable column: rows written before it hold NULL, which means the run's own rule.
Only ``safecli evaluate`` writes the table and no report reads it, so a safecli at this
revision still reads a database at 0003.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None
READ_COMPATIBLE = True


def upgrade() -> None:
    with op.batch_alter_table("evaluations") as batch:
        batch.add_column(sa.Column("mask_rule", sa.String(16), nullable=True))
    op.execute("UPDATE schema_info SET value = '4' WHERE key = 'schema_version'")
