"""Opening the result store: URL resolution, SQLite pragmas, schema creation and checks.

One engine per process. SQLite gets WAL (readers never block the writer) and a busy
timeout (writers wait for each other instead of failing with "database is locked").
"""

from __future__ import annotations

import os
from pathlib import Path

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, OperationalError, SQLAlchemyError

DEFAULT_DB = "sqlite:///results/safecli.db"
SQLITE_BUSY_TIMEOUT_MS = 60_000


class StoreError(RuntimeError):
    """The database cannot be used; the message is fit for one line on stderr."""


def resolve_url(url: str | None) -> str:
    """``--db`` beats ``SAFECLI_DB`` beats the default SQLite file under results/."""
    return url or os.environ.get("SAFECLI_DB") or DEFAULT_DB


def mask_url(url: str) -> str:
    """The URL with any password replaced by ***, for logs, progress and provenance."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except (ArgumentError, ValueError):
        return "<unparseable database URL>"


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.close()


def make_engine(url: str | None = None, *, create: bool = True, check: bool = True) -> Engine:
    """Open (and with ``create`` make) the store, or raise `StoreError` with one clear line.

    ``check=False`` skips the schema check (``safecli db upgrade`` opens old databases)."""
    url = resolve_url(url)
    shown = mask_url(url)
    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError):
        raise StoreError(f"not a database URL: {shown}") from None
    try:
        if parsed.get_backend_name() == "sqlite":
            database = parsed.database or ""
            if database and database != ":memory:":
                if not create and not Path(database).exists():
                    raise StoreError(f"no database at {shown}")
                try:
                    Path(database).parent.mkdir(parents=True, exist_ok=True)
                except OSError as e:
                    raise StoreError(f"cannot create database {shown}: {e.strerror}") from None
            engine = create_engine(parsed, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})
            event.listen(engine, "connect", _sqlite_pragmas)
        else:
            engine = create_engine(parsed, pool_pre_ping=True, connect_args=_connect_args(parsed))
    except StoreError:
        raise
    except (ImportError, ModuleNotFoundError) as e:
        raise StoreError(f"database driver missing for {shown}: {e}") from None
    except (ArgumentError, SQLAlchemyError, ValueError) as e:
        raise StoreError(f"cannot open database {shown}: {_first_line(e)}") from None
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
    except SQLAlchemyError as e:
        engine.dispose()
        raise StoreError(f"cannot reach database {shown}: {_first_line(e)}") from None
    if check:
        ensure_schema(engine, create=create)
    return engine


def _connect_args(parsed) -> dict:
    # Fail fast on an unreachable server instead of hanging on the OS default.
    if parsed.get_backend_name() == "postgresql":
        # TCP keepalives: a server that vanishes from the network (no reset) is noticed in
        # about 25 s instead of the OS's two hours, so the job's retry or failure can follow.
        return {
            "connect_timeout": 10,
            "keepalives": 1,
            "keepalives_idle": 10,
            "keepalives_interval": 5,
            "keepalives_count": 3,
        }
    return {}


def _first_line(e: BaseException) -> str:
    orig = getattr(e, "orig", None) or e
    return str(orig).strip().splitlines()[0] if str(orig).strip() else type(e).__name__


# Any fixed 64-bit number: the PostgreSQL advisory lock that serialises schema creation.
_SCHEMA_LOCK_KEY = 0x5AFEC11


def _create_tables(engine: Engine) -> None:
    """Create a fresh database's tables at the newest schema in one locked transaction, so
    that workers starting together on a fresh database do not race each other's CREATE
    TABLE (a duplicate-table error); an existing database is left as it is."""
    from safecli.store import migrations

    with engine.begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _SCHEMA_LOCK_KEY})
        elif engine.dialect.name == "sqlite":
            conn.exec_driver_sql("BEGIN IMMEDIATE")  # the write lock, waiting on busy_timeout
        if migrations.current_revision(conn) is None:
            migrations.create_fresh(conn)


def ensure_schema(engine: Engine, *, create: bool = True) -> None:
    """Create a fresh database at the newest schema; refuse one this safecli cannot use.

    ``create`` (writing commands) needs the newest revision; reading commands accept an
    older one whose missing migrations are all read-compatible (safecli.store.migrations).
    """
    from safecli.store import migrations

    shown = mask_url(str(engine.url))
    try:
        if create:
            _create_tables(engine)
        with engine.connect() as conn:
            st = migrations.status(conn)
    except OperationalError as e:
        raise StoreError(f"cannot use database {shown}: {_first_line(e)}") from None
    except migrations.SchemaMismatch as e:
        raise StoreError(str(e)) from None
    if st.current is None:
        raise StoreError("database has no safecli schema")
    if st.pending and (create or not st.read_compatible):
        raise StoreError(
            f"database schema is at revision {st.current}, this safecli needs {st.head}: "
            f"run `safecli db upgrade --db {shown}` (it keeps a backup of a SQLite file)"
        )
