"""Schema migrations (Alembic), shipped inside the package.

Rules:

- A fresh database is created at the newest schema (``Base.metadata``) and stamped with
  the head revision, in one locked transaction.
- A database made before safecli used Alembic (``schema_info`` says 1, no
  ``alembic_version``) is at the baseline, ``0001``.
- Writing commands need the head revision; an older database is refused with one line
  saying to run ``safecli db upgrade``. Reading commands (status, report, runs list) also
  accept an older database when every migration it lacks declares ``READ_COMPATIBLE``.
- Every schema change is a new file under ``versions/`` (which also writes its number into
  ``schema_info``, so an older safecli refuses the database) and a test that upgrades a
  copy of ``reports/design/paper.db`` (tests/test_migrations.py).
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass

from sqlalchemy import Connection, Engine, inspect, text

BASELINE = "0001"


class SchemaMismatch(RuntimeError):
    """The database's schema is not one this safecli can use as asked."""


def _config():
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(importlib.resources.files(__name__)))
    return cfg


def _script():
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(_config())


def head() -> str:
    return _script().get_current_head()


def current_revision(conn: Connection) -> str | None:
    """The database's revision: ``alembic_version``, else the baseline for a pre-Alembic
    safecli database, else None (no safecli tables at all)."""
    tables = set(inspect(conn).get_table_names())
    if "alembic_version" in tables:
        return conn.execute(text("SELECT version_num FROM alembic_version")).scalar()
    if "schema_info" in tables:
        version = conn.execute(
            text("SELECT value FROM schema_info WHERE key = 'schema_version'")
        ).scalar()
        if version == "1":
            return BASELINE
        raise SchemaMismatch(f"database schema version {version} without a migration record")
    if "runs" in tables:
        raise SchemaMismatch("database has a runs table but no safecli schema record")
    return None


@dataclass
class Status:
    current: str | None
    head: str
    pending: list[str]  # revisions an upgrade would apply, oldest first
    read_compatible: bool  # can this safecli read the database as it is?


def status(conn: Connection) -> Status:
    script = _script()
    cur = current_revision(conn)
    top = script.get_current_head()
    known = {r.revision for r in script.walk_revisions()}
    if cur is not None and cur not in known:
        raise SchemaMismatch(
            f"database schema revision {cur} is newer than this safecli's ({top}); "
            "use a newer safecli"
        )
    pending = []
    if cur is not None and cur != top:
        pending = [r.revision for r in script.iterate_revisions(top, cur)][::-1]
    ok = all(getattr(script.get_revision(r).module, "READ_COMPATIBLE", False) for r in pending)
    return Status(cur, top, pending, ok)


def create_fresh(conn: Connection) -> None:
    """A new database at the newest schema, stamped at head (caller holds the lock)."""
    from alembic.runtime.migration import MigrationContext

    from safecli.store.schema import SCHEMA_VERSION, Base, SchemaInfo

    Base.metadata.create_all(conn, checkfirst=True)
    conn.execute(
        SchemaInfo.__table__.insert().values(key="schema_version", value=str(SCHEMA_VERSION))
    )
    MigrationContext.configure(conn).stamp(_script(), "head")


def upgrade(engine: Engine) -> tuple[str | None, str]:
    """Bring the database to head; return (revision before, revision after)."""
    from alembic import command

    with engine.begin() as conn:
        st = status(conn)
        if st.current is None:
            create_fresh(conn)
            return None, st.head
        if not st.pending:
            return st.current, st.head
        cfg = _config()
        cfg.attributes["connection"] = conn
        if "alembic_version" not in inspect(conn).get_table_names():
            command.stamp(cfg, BASELINE)
        command.upgrade(cfg, "head")
    return st.current, st.head


def backup_sqlite(engine: Engine, folder, revision: str):
    """Copy a SQLite database (consistently, through SQLite's backup API) into ``folder``
    before an upgrade; return the copy's path, or None for a server database."""
    import sqlite3
    from datetime import UTC, datetime
    from pathlib import Path

    database = engine.url.database
    if engine.dialect.name != "sqlite" or database in (None, "", ":memory:"):
        return None
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    target = folder / f"{Path(database).stem}-rev{revision}-{stamp}.db"
    src, dst = sqlite3.connect(database), sqlite3.connect(target)
    try:
        src.backup(dst)
    finally:
        src.close()
        dst.close()
    return target
