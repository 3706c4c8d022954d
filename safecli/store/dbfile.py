"""Noticing that a SQLite database file was deleted or replaced under a running job.

SQLite keeps writing to the file it opened: once that file is unlinked (or a new file
renamed over its path) every later row goes to an inode nobody can open again, and a run
would end "finished" with nothing kept. The job records the file's identity (device and
inode) when it opens the store and checks it before each checkpoint's writes and before a
run is marked finished.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from sqlalchemy import Engine

from safecli.store.engine import StoreError
from safecli.store.urls import sqlite_path


@dataclass(frozen=True)
class DatabaseFile:
    path: str | None  # None: not a file (PostgreSQL): nothing to watch
    identity: tuple[int, int] | None

    @classmethod
    def of(cls, engine: Engine) -> DatabaseFile:
        database = sqlite_path(engine.url)
        if database is None:
            return cls(None, None)
        path = os.path.abspath(database)
        try:
            st = os.stat(path)
        except OSError as e:
            raise StoreError(f"database file {path}: {e.strerror}") from None
        return cls(path, (st.st_dev, st.st_ino))

    def check(self) -> None:
        """Raise `StoreError` if the file is gone or another file now sits at its path."""
        if self.path is None:
            return
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            raise StoreError(
                f"database file {self.path} was deleted during the run; "
                "rows written since went with it"
            ) from None
        if (st.st_dev, st.st_ino) != self.identity:
            raise StoreError(
                f"database file {self.path} was replaced during the run; "
                "rows written since went to the old file"
            )


class ReadOnlyDatabase(RuntimeError):
    """The database cannot be written (a fault, exit 1); the message is one line."""


def _tables_not_writable(conn) -> list[str]:
    """safecli's tables in the connection's schema that its user may not change (a role
    granted SELECT only): PostgreSQL says so per table, without a write to try."""
    from sqlalchemy import text

    from safecli.store.schema import Base

    rows = conn.execute(
        text(
            "SELECT c.relname FROM pg_class c JOIN pg_namespace n ON n.oid = c.relnamespace "
            "WHERE n.nspname = current_schema() AND c.relkind = 'r' "
            "AND c.relname = ANY(:names) "
            "AND NOT has_table_privilege(c.oid, 'INSERT, UPDATE, DELETE') ORDER BY 1"
        ),
        {"names": sorted(Base.metadata.tables)},
    )
    return [r[0] for r in rows]


def require_writable(engine: Engine, shown: str | None = None) -> None:
    """Refuse, before any work or backup, a database this process cannot write: a write
    that is rolled back at once (SQLite: set ``user_version`` to itself; PostgreSQL: a
    read-only transaction, e.g. a standby, or a user without write privileges on the
    tables). Without it a command would find out only at its first write, after the
    driver's retries and with SQL text to show."""
    from sqlalchemy import text
    from sqlalchemy.exc import OperationalError

    from safecli.store.engine import mask_url

    shown = shown or mask_url(str(engine.url))  # ``shown``: the URL as the user typed it
    denied: list[str] = []
    with engine.connect() as conn:
        try:
            if engine.dialect.name == "sqlite":
                version = conn.exec_driver_sql("PRAGMA user_version").scalar()
                conn.exec_driver_sql(f"PRAGMA user_version = {int(version)}")
                read_only = False
            elif engine.dialect.name == "postgresql":
                read_only = conn.execute(text("SHOW transaction_read_only")).scalar() == "on"
                denied = [] if read_only else _tables_not_writable(conn)
            else:
                read_only = False
        except OperationalError as e:
            if "readonly" not in str(e.orig).replace(" ", "").lower():
                raise
            read_only = True
        finally:
            conn.rollback()
    if denied:
        raise ReadOnlyDatabase(
            f"database {shown}: user {engine.url.username or '(default)'} may not write "
            f"table(s) {', '.join(denied)}: nothing was changed (grant it INSERT, UPDATE "
            "and DELETE on them, or use a user that has them)"
        )
    if read_only:
        where = sqlite_path(engine.url)
        why = f"check the permissions of {where} and its folder" if where else "a read-only server"
        raise ReadOnlyDatabase(f"database {shown} is read-only: nothing was changed ({why})")
