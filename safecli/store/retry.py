"""Riding out a database that is briefly away: store calls retried with backoff.

A PostgreSQL server restarting, a dropped connection or a SQLite writer holding the lock
past the busy timeout surface as `OperationalError` (or a DBAPI error that invalidated the
connection); only those are retried. Other operational errors (a read-only file, a full
disk, a foreign schema) raise `StoreError` naming the cause at once, and so does every
other database error: a caller outside the store catches `StoreError` alone. Every store call
that is wrapped here is idempotent (an upsert on a natural key, or a read), so running it
again is safe; each try opens a fresh session, and the engine's ``pool_pre_ping`` replaces
dead pooled connections.

When the database stays away longer than ``$SAFECLI_DB_RETRY_SECONDS`` (default 60), the
call raises `StoreError` with one line that names the masked URL and the cause. The job then
fails with that line, its runs are left to go stale and show as interrupted, and the next
``safecli run`` resumes them from their last checkpoint.
"""

from __future__ import annotations

import functools
import logging
import os
import time
from collections.abc import Callable
from typing import ParamSpec, TypeVar

from sqlalchemy import Engine
from sqlalchemy.exc import DBAPIError, OperationalError, SQLAlchemyError

from safecli.store.engine import StoreError, mask_url
from safecli.store.urls import scrub

DEFAULT_RETRY_SECONDS = 60.0
FIRST_DELAY_S = 0.25
MAX_DELAY_S = 5.0

log = logging.getLogger("safecli.store")

P = ParamSpec("P")
T = TypeVar("T")


def retry_budget_s() -> float:
    """Seconds a store call keeps retrying before it gives up (``0`` = one try only)."""
    raw = os.environ.get("SAFECLI_DB_RETRY_SECONDS")
    try:
        return max(0.0, float(raw)) if raw else DEFAULT_RETRY_SECONDS
    except ValueError:
        return DEFAULT_RETRY_SECONDS


# What can heal by waiting: a connection refused, reset or timed out, a server restarting,
# a lock held by another writer. Anything else (a read-only file, a full disk, a missing
# table, a wrong password) will fail the same way on every try, so it is reported at once.
_HEALABLE_MESSAGES = (
    "database is locked",
    "database table is locked",
    "connection refused",
    "connection reset",
    "connection timed out",
    "timeout expired",
    "server closed the connection",
    "terminating connection",
    "the database system is starting up",
    "the database system is shutting down",
    "the database system is in recovery mode",
    "could not receive data",
    "could not send data",
    "consuming input failed",
    "ssl syscall error",
    "eof detected",
    "no route to host",
    "network is unreachable",
    "the connection is closed",
    "connection is lost",
    "broken pipe",
)
# PostgreSQL SQLSTATEs: connection exceptions (class 08), admin/crash shutdown, cannot
# connect now, too many connections, serialization failure, deadlock, lock not available.
_HEALABLE_SQLSTATES = {"57P01", "57P02", "57P03", "53300", "40001", "40P01", "55P03"}


def _sqlstate(orig: BaseException) -> str | None:
    return getattr(orig, "sqlstate", None) or getattr(orig, "pgcode", None)


def is_transient(e: BaseException) -> bool:
    """An error that a later try may not meet: the server away, a lock, a dropped link."""
    if isinstance(e, DBAPIError) and e.connection_invalidated:
        return True
    if not isinstance(e, OperationalError | DBAPIError):
        return False
    orig = getattr(e, "orig", None) or e
    state = _sqlstate(orig)
    if state and (state.startswith("08") or state in _HEALABLE_SQLSTATES):
        return True
    message = str(orig).lower()
    return any(marker in message for marker in _HEALABLE_MESSAGES)


def describe(e: BaseException, engine: Engine) -> str:
    """The cause in one line, with the URL's password (in any of its forms) never shown."""
    orig = getattr(e, "orig", None) or e
    text = str(orig).strip()
    line = text.splitlines()[0] if text else type(orig).__name__
    return scrub(line, engine.url)


def _at_once(e: BaseException, engine: Engine) -> str:
    """The one line of an error no wait can heal: an operational one by its cause alone
    (a read-only file, a full disk), any other with its kind (an integrity error, …)."""
    kind = "" if isinstance(e, OperationalError) else f"{type(e).__name__}: "
    return f"database {mask_url(str(engine.url))}: {kind}{describe(e, engine)}"


def retrying(fn: Callable[P, T]) -> Callable[P, T]:
    """Retry ``fn(engine, ...)`` on transient database errors, with exponential backoff."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> T:
        engine = args[0] if args else kwargs["engine"]
        budget = retry_budget_s()
        start = time.monotonic()
        delay = FIRST_DELAY_S
        tries = 0
        while True:
            tries += 1
            try:
                return fn(*args, **kwargs)
            except (OperationalError, DBAPIError) as e:
                if not is_transient(e):
                    raise StoreError(_at_once(e, engine)) from None
                waited = time.monotonic() - start
                if waited + delay > budget:
                    raise StoreError(
                        f"database {mask_url(str(engine.url))} unavailable "
                        f"({tries} tries over {waited:.0f} s): {describe(e, engine)}"
                    ) from None
                if tries == 1:
                    log.warning(
                        "safecli: database %s unavailable, retrying for up to %.0f s: %s",
                        mask_url(str(engine.url)),
                        budget,
                        describe(e, engine),
                    )
                time.sleep(delay)
                delay = min(MAX_DELAY_S, delay * 2)
            except SQLAlchemyError as e:
                raise StoreError(_at_once(e, engine)) from None

    return wrapper
