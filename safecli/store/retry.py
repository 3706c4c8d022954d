"""Riding out a database that is briefly away: store calls retried with backoff.

A PostgreSQL server restarting, a dropped connection or a SQLite writer holding the lock
past the busy timeout all surface as `OperationalError` (or a DBAPI error that
invalidated the connection). Every store call that is wrapped here is idempotent (an upsert
on a natural key, or a read), so running it again is safe; each try opens a fresh session,
and the engine's ``pool_pre_ping`` replaces dead pooled connections.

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
from sqlalchemy.exc import DBAPIError, OperationalError

from safecli.store.engine import StoreError, mask_url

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


def is_transient(e: BaseException) -> bool:
    """An error that a later try may not meet: the server away, a lock, a dropped link."""
    if isinstance(e, OperationalError):
        return True
    return isinstance(e, DBAPIError) and bool(e.connection_invalidated)


def describe(e: BaseException, engine: Engine) -> str:
    """The cause in one line, with the URL's password (if any) never shown."""
    orig = getattr(e, "orig", None) or e
    text = str(orig).strip()
    line = text.splitlines()[0] if text else type(orig).__name__
    password = engine.url.password
    if password:
        line = line.replace(str(password), "***")
    return line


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
                    raise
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

    return wrapper
