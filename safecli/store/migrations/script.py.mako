"""${message}

Revision ID: ${up_revision}
Revises: ${down_revision | comma,n}
Create Date: ${create_date}
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = ${repr(up_revision)}
down_revision = ${repr(down_revision)}
branch_labels = None
depends_on = None
# True when a safecli at this revision can still *read* a database one revision older
# (status, report, runs list work before `safecli db upgrade`).
READ_COMPATIBLE = False


def upgrade() -> None:
    ${upgrades if upgrades else "pass"}
