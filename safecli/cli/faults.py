"""The one line a fault is reported as (exit code 1), whatever raised it.

Bad input is `safecli.validation.BadInput` (exit 2). Everything else that escapes a
command is a fault: a damaged file, a full disk, a read-only database, a bug. The user
sees one line saying what failed and, where there is one, what to do — never a Python
traceback, SQL text or a library's advice — and ``safecli --debug`` (or ``SAFECLI_DEBUG=1``)
shows the traceback instead. Any database URL the line might quote is masked.
"""

from __future__ import annotations

import errno
import os

DEBUG_ENV = "SAFECLI_DEBUG"

# What to do about the OS errors a user can fix.
_OS_ADVICE = {
    errno.ENOSPC: "free space on that disk, or write elsewhere",
    errno.EDQUOT: "free space within your quota, or write elsewhere",
    errno.EROFS: "that file system is read-only: write elsewhere",
    errno.EACCES: "check its permissions, or write elsewhere",
    errno.EPERM: "check its permissions, or write elsewhere",
    errno.ENAMETOOLONG: "use a shorter name",
    errno.EISDIR: "give a file name, not a folder",
    errno.ENOTDIR: "a part of that path is a file, not a folder",
    errno.ENOENT: "check the path",
}


def debugging() -> bool:
    return bool(os.environ.get(DEBUG_ENV))


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def fault_message(e: BaseException, *urls) -> str:
    """One line for fault ``e``; ``urls``: database URLs whose secrets it must not show."""
    from safecli.store.urls import scrub

    return scrub(one_line(_describe(e)), *urls)


def _describe(e: BaseException) -> str:
    from sqlalchemy.exc import SQLAlchemyError

    from safecli.runner.checkpoints import CheckpointWriteError
    from safecli.runner.policies import PolicyFileError
    from safecli.store.dbfile import ReadOnlyDatabase

    if isinstance(e, PolicyFileError | CheckpointWriteError | ReadOnlyDatabase):
        return str(e)
    if isinstance(e, SQLAlchemyError):
        return database_error(e)
    if isinstance(e, OSError) and e.strerror:
        return os_error(e)
    first = (str(e).strip().splitlines() or [""])[0]
    cause = f"{type(e).__name__}: {first}" if first else type(e).__name__
    return f"internal error ({cause}); run again with --debug for the traceback"


def os_error(e: OSError) -> str:
    """``PATH: reason; what to do`` for an OS error."""
    where = f"{e.filename}: " if e.filename else ""
    advice = _OS_ADVICE.get(e.errno or -1)
    return f"{where}{e.strerror}" + (f"; {advice}" if advice else "")


def database_error(e: BaseException) -> str:
    """The driver's first line, without SQLAlchemy's ``[SQL: …]`` and background link."""
    orig = getattr(e, "orig", None) or e
    text = str(orig).split("[SQL:")[0].split("(Background on this error")[0].strip()
    first = (text.splitlines() or [type(orig).__name__])[0]
    hint = ""
    if "readonly" in first.replace("-", "").replace(" ", "").lower():
        hint = "; the database file (or its folder) is read-only: check its permissions"
    return f"database error: {first}{hint}"
