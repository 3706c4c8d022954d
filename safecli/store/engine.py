"""Opening the result store: URL resolution, SQLite pragmas, schema creation and checks.

One engine per process. SQLite gets WAL (readers never block the writer) and a busy
timeout (writers wait for each other instead of failing with "database is locked").
"""

from __future__ import annotations

import os
from pathlib import Path
from urllib.parse import quote

from sqlalchemy import Engine, create_engine, event, inspect, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, DatabaseError, OperationalError, SQLAlchemyError

from safecli.store import urls
from safecli.store.schema import Base, SchemaInfo

DEFAULT_DB = "sqlite:///results/safecli.db"
SQLITE_BUSY_TIMEOUT_MS = 60_000


class StoreError(RuntimeError):
    """The database cannot be used; the message is fit for one line on stderr. The one
    error a store call raises (`safecli.store.retry` turns SQLAlchemy's into it)."""


# The handle a caller holds on an open store (what `make_engine` returns): callers name it
# by this name, so none outside the store needs SQLAlchemy to say what it holds.
Store = Engine


def resolve_url(url: str | None) -> str:
    """``--db`` beats ``SAFECLI_DB`` beats the default SQLite file under results/."""
    return url or os.environ.get("SAFECLI_DB") or DEFAULT_DB


def mask_url(url: str) -> str:
    """The URL with every password form replaced by ***, for logs, progress and reports."""
    return urls.mask_url(url)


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
    parsed = parse_url(url)
    if create and urls.is_sqlite_memory(parsed):
        raise StoreError(
            f"in-memory SQLite ({shown}) cannot hold results: every process gets its own "
            "database, gone when it exits; give a file, e.g. sqlite:///results/safecli.db"
        )
    try:
        if parsed.get_backend_name() == "sqlite":
            database = urls.sqlite_path(parsed)
            if database:
                if not create and not Path(database).exists():
                    raise StoreError(f"no database at {shown}")
                try:
                    Path(database).parent.mkdir(parents=True, exist_ok=True)
                except OSError as e:
                    raise StoreError(f"cannot create database {shown}: {e.strerror}") from None
                _probe_sqlite_file(Path(database), shown)
            engine = create_engine(parsed, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})
            event.listen(engine, "connect", _sqlite_pragmas)
        else:
            engine = create_engine(parsed, pool_pre_ping=True, connect_args=_connect_args(parsed))
    except StoreError:
        raise
    except (ImportError, ModuleNotFoundError) as e:
        raise StoreError(f"database driver missing for {shown}: {e}") from None
    except (ArgumentError, SQLAlchemyError, ValueError) as e:
        raise StoreError(f"cannot open database {shown}: {_first_line(e, url)}") from None
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
    except SQLAlchemyError as e:
        engine.dispose()
        raise StoreError(f"cannot reach database {shown}: {_first_line(e, url)}") from None
    if check:
        ensure_schema(engine, create=create)
    elif parsed.get_backend_name() != "sqlite":  # SQLite: probed read-only above
        try:
            with engine.connect() as conn:
                _check_not_foreign(conn, shown)
        except StoreError:
            engine.dispose()
            raise
    return engine


def _probe_sqlite_file(path: Path, shown: str) -> None:
    """Look at an existing SQLite file read-only before the real engine touches it: its
    pragmas (WAL) would rewrite the header of another application's database."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    probe = create_engine(f"sqlite:///file:{quote(str(path.resolve()))}?mode=ro&uri=true")
    try:
        with probe.connect() as conn:
            _check_not_foreign(conn, shown)
    except (OperationalError, DatabaseError) as e:
        raise StoreError(f"cannot use database {shown}: {_first_line(e)}") from None
    finally:
        probe.dispose()


def parse_url(url: str):
    """The SQLAlchemy URL of ``url``, or `StoreError` naming it (masked) as not a URL."""
    shown = mask_url(url)
    if urls.password_needs_encoding(url):
        raise StoreError(
            f"database URL {shown}: percent-encode the password's @ / ? # (as %40 %2F %3F %23)"
        )
    try:
        return make_url(url)
    except (ArgumentError, ValueError):
        raise StoreError(
            f"not a database URL: {shown} (e.g. sqlite:///results/safecli.db)"
        ) from None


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


def _first_line(e: BaseException, url=None) -> str:
    orig = getattr(e, "orig", None) or e
    line = str(orig).strip().splitlines()[0] if str(orig).strip() else type(e).__name__
    return urls.scrub(line, url) if url is not None else line


# Any fixed 64-bit number: the PostgreSQL advisory lock that serialises schema creation.
_SCHEMA_LOCK_KEY = 0x5AFEC11


# Tables safecli makes (Alembic's bookkeeping table included, for migrated stores).
_OWN_EXTRA = {"alembic_version"}


# What every safecli database has held since its first schema: one that claims a safecli
# schema version (schema_info, alembic_version) without these is another application's.
_CORE_COLUMNS = {
    "schema_info": {"key", "value"},
    "runs": {"id", "config_hash", "seed", "env", "algo", "status"},
}


def _check_not_foreign(conn, shown: str) -> bool:
    """Refuse a database that another application uses; True if it holds safecli's schema.

    The one test every command runs (read-only) before it writes anything, `db upgrade`
    included: a table safecli does not make, a table of safecli's name without safecli's
    columns, a schema record (schema_info, alembic_version) without safecli's core tables,
    or rows in safecli's tables without a schema record all mean the database is not
    (only) safecli's."""
    inspector = inspect(conn)
    names = {n for n in inspector.get_table_names() if not n.startswith("sqlite_")}
    ours = set(Base.metadata.tables)
    foreign = sorted(names - ours - _OWN_EXTRA)
    if foreign:
        raise StoreError(
            f"database {shown} holds tables safecli did not make ({', '.join(foreign[:5])}); "
            "use an empty database or a new file"
        )

    def lacks_core(name: str) -> bool:
        return name not in names or not _CORE_COLUMNS[name] <= {
            c["name"] for c in inspector.get_columns(name)
        }

    if "schema_info" in names and lacks_core("schema_info"):
        raise StoreError(
            f"database {shown}: table 'schema_info' is not safecli's (columns differ); "
            "use an empty database or a new file"
        )
    versioned = (
        "schema_info" in names
        and conn.execute(select(SchemaInfo.value).where(SchemaInfo.key == "schema_version")).first()
        is not None
    ) or "alembic_version" in names
    if versioned:
        missing = [name for name in _CORE_COLUMNS if lacks_core(name)]
        if missing:
            raise StoreError(
                f"database {shown} has a schema record but no safecli {missing[0]!r} table: "
                "another application's database; use an empty database or a new file"
            )
        return True  # an older revision may lack later columns: migrations, not refusal
    for name in sorted(names & ours):
        have = {c["name"] for c in inspector.get_columns(name)}
        want = set(Base.metadata.tables[name].columns.keys())
        if not want <= have:
            raise StoreError(
                f"database {shown}: table {name!r} is not safecli's (columns differ); "
                "use an empty database or a new file"
            )
    for name in sorted(names & ours):
        if conn.execute(select(Base.metadata.tables[name]).limit(1)).first() is not None:
            raise StoreError(
                f"database {shown}: table {name!r} holds rows but no safecli schema "
                "version; use an empty database or a new file"
            )
    return False


def _create_tables(engine: Engine) -> None:
    """Check, then create a fresh database's tables at the newest schema, in one locked
    transaction, so that workers starting together on a fresh database do not race each
    other's CREATE TABLE (a duplicate-table error) or see tables without their version
    record; an existing safecli database is left as it is (migrations upgrade it)."""
    from safecli.store import migrations

    shown = mask_url(str(engine.url))
    with engine.begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _SCHEMA_LOCK_KEY})
        elif engine.dialect.name == "sqlite":
            conn.exec_driver_sql("BEGIN IMMEDIATE")  # the write lock, waiting on busy_timeout
        _check_not_foreign(conn, shown)
        if migrations.current_revision(conn) is None:
            migrations.create_fresh(conn)


def ensure_schema(engine: Engine, *, create: bool = True) -> None:
    """Create a fresh database at the newest schema; refuse one of another application or
    one this safecli cannot use.

    ``create`` (writing commands) needs the newest revision; reading commands accept an
    older one whose missing migrations are all read-compatible (safecli.store.migrations).
    """
    from safecli.store import migrations

    shown = mask_url(str(engine.url))
    try:
        if create:
            _create_tables(engine)
        with engine.connect() as conn:
            if not create and not _check_not_foreign(conn, shown):
                raise StoreError(f"database {shown} has no safecli schema")
            st = migrations.status(conn)
    except (OperationalError, DatabaseError) as e:
        raise StoreError(f"cannot use database {shown}: {_first_line(e, engine.url)}") from None
    except migrations.SchemaMismatch as e:
        raise StoreError(f"database {shown}: {e}") from None
    if st.current is None:
        raise StoreError(f"database {shown} has no safecli schema")
    if st.pending and (create or not st.read_compatible):
        raise StoreError(
            f"database schema is at revision {st.current}, this safecli needs {st.head}: "
            f"run `safecli db upgrade --db {shown}` (it keeps a backup of a SQLite file)"
        )
