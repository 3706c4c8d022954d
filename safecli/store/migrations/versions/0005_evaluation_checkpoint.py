"""Which kept network a re-evaluation ran (``safecli evaluate --deploy best``).

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-20

One nullable column: rows written before it hold NULL, the last iterate — the only kept
network ``safecli evaluate`` could run before. No report reads the table, so a safecli at
this revision still reads a database at 0004.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None
READ_COMPATIBLE = True


def upgrade() -> None:
    with op.batch_alter_table("evaluations") as batch:
        batch.add_column(sa.Column("checkpoint", sa.String(8), nullable=True))
    op.execute("UPDATE schema_info SET value = '5' WHERE key = 'schema_version'")
