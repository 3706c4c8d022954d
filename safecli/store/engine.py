"""Opening the result store: URL resolution, SQLite pragmas, schema creation and checks.

One engine per process. SQLite gets WAL (readers never block the writer) and a busy
timeout (writers wait for each other instead of failing with "database is locked").
"""

from __future__ import annotations

import os
from pathlib import Path

from sqlalchemy import Engine, create_engine, event, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, OperationalError, SQLAlchemyError
from sqlalchemy.orm import Session

from safecli.store.schema import SCHEMA_VERSION, Base, SchemaInfo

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


def make_engine(url: str | None = None, *, create: bool = True) -> Engine:
    """Open (and with ``create`` make) the store, or raise `StoreError` with one clear line."""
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
    """Create missing tables in one locked transaction, so that workers starting together on
    a fresh database do not race each other's CREATE TABLE (a duplicate-table error)."""
    with engine.begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _SCHEMA_LOCK_KEY})
        elif engine.dialect.name == "sqlite":
            conn.exec_driver_sql("BEGIN IMMEDIATE")  # the write lock, waiting on busy_timeout
        Base.metadata.create_all(conn, checkfirst=True)


def ensure_schema(engine: Engine, *, create: bool = True) -> None:
    """Create missing tables (idempotent) and refuse a database of another schema version."""
    try:
        if create:
            _create_tables(engine)
        with Session(engine) as s:
            row = s.get(SchemaInfo, "schema_version")
            if row is None:
                if not create:
                    raise StoreError("database has no safecli schema")
                s.add(SchemaInfo(key="schema_version", value=str(SCHEMA_VERSION)))
                try:
                    s.commit()
                except SQLAlchemyError:  # another process wrote it first
                    s.rollback()
                row = s.execute(
                    select(SchemaInfo).where(SchemaInfo.key == "schema_version")
                ).scalar_one()
            found = int(row.value)
    except OperationalError as e:
        raise StoreError(
            f"cannot use database {mask_url(str(engine.url))}: {_first_line(e)}"
        ) from None
    if found != SCHEMA_VERSION:
        newer = "newer" if found > SCHEMA_VERSION else "older"
        raise StoreError(
            f"database schema version {found} is {newer} than this safecli's "
            f"({SCHEMA_VERSION}); use a matching safecli or a fresh database"
        )
