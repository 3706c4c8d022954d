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
