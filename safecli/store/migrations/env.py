"""Alembic's environment for safecli: always run on a connection safecli hands over
(``config.attributes["connection"]``), never from an alembic.ini URL."""

from __future__ import annotations

from alembic import context

from safecli.store.schema import Base

connection = context.config.attributes["connection"]
context.configure(
    connection=connection,
    target_metadata=Base.metadata,
    render_as_batch=True,  # SQLite cannot ALTER most things: batch mode copies the table
)
with context.begin_transaction():
    context.run_migrations()
