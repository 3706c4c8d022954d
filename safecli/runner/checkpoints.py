"""Resumable state on disk: written atomically, loaded with ``weights_only=True``.

``weights_only`` loading accepts tensors, numbers, strings and containers only, so a
tampered checkpoint file cannot run code when it is read back. Every file carries
``FORMAT``; a file written in another layout (an older safecli) is treated as absent, so
the run starts that part afresh instead of failing on a missing key.

The previous state is kept beside the newest one (``.prev``, a rename, no copy). A file
that cannot be loaded (truncated, empty, random bytes) is moved aside as ``.corrupt`` with
one warning line naming it, and loading falls back to the previous state, else to none: a
damaged file never blocks a run, and never silently disappears.
"""

from __future__ import annotations

import errno
import logging
import os
from pathlib import Path

import torch

FORMAT = 2  # bump when the layout of a trainer's state changes (2: packed replay rows)
log = logging.getLogger(__name__)


class CheckpointWriteError(OSError):
    """A checkpoint could not be written (full disk, no permission): the cause, named."""


def _prev(path: Path) -> Path:
    return path.with_name(path.name + ".prev")


class _WriteRecorder:
    """A binary file that remembers the OS error of a failed write: torch's zip writer
    turns it into a bare ``RuntimeError: … unexpected pos …``, which names no cause."""

    def __init__(self, f):
        self.f, self.error = f, None

    def write(self, data) -> int:
        try:
            return self.f.write(data)
        except OSError as e:
            self.error = self.error or e
            raise

    def flush(self) -> None:
        self.f.flush()

    def __getattr__(self, name):
        return getattr(self.f, name)


def torch_save(obj, tmp: Path) -> None:
    """``torch.save`` to ``tmp`` and fsync; a failed write raises the OS's error (ENOSPC,
    EDQUOT …), not torch's text."""
    with open(tmp, "wb") as raw:
        f = _WriteRecorder(raw)
        try:
            torch.save(obj, f)
            f.flush()
        except RuntimeError:
            if f.error is not None:
                raise f.error from None
            raise
        os.fsync(raw.fileno())


def write_error(path: Path, what: str, e: BaseException) -> BaseException:
    """The one-line error for a file that could not be written: the path, the OS's reason
    and, for a full disk, the disk."""
    if not isinstance(e, OSError) or e.errno is None:
        return e
    code = errno.errorcode.get(e.errno, str(e.errno))
    where = ""
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        import shutil

        try:
            free = shutil.disk_usage(path.parent).free
            where = f"; the disk holding {path.parent} is full ({free / 2**20:.1f} MiB free)"
        except OSError:
            where = f"; the disk holding {path.parent} is full"
    return CheckpointWriteError(
        e.errno, f"cannot write {what} {path}: {os.strerror(e.errno)} ({code}){where}"
    )


def save_atomic(path: Path, state: dict) -> None:
    """Write to a temporary name, fsync, then rename: a kill leaves the old file intact.

    On failure the temporary file is removed and the OS's reason (e.g. ENOSPC) raised,
    naming the disk."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        torch_save({**state, "format": FORMAT}, tmp)
    except BaseException as e:
        error = write_error(path, "checkpoint", e)  # the free space before the cleanup
        tmp.unlink(missing_ok=True)
        if error is e:
            raise
        raise error from None
    if path.exists():
        os.replace(path, _prev(path))
    os.replace(tmp, path)


def load(path: Path) -> dict | None:
    """The newest loadable state saved at ``path`` (or its previous one); None if neither
    exists, loads, or has this format."""
    for candidate in (path, _prev(path)):
        if not candidate.exists():
            continue
        try:
            state = torch.load(candidate, weights_only=True)
            if not isinstance(state, dict):
                raise ValueError("not a checkpoint")
        except Exception as e:  # noqa: BLE001 - any unreadable file is set aside the same way
            fallback = (
                "the previous checkpoint"
                if candidate == path and _prev(path).exists()
                else "scratch"
            )
            quarantine(candidate, _reason(e), fallback)
            continue
        if state.get("format") != FORMAT:
            log.warning("ignoring %s: written in an older checkpoint format", candidate)
            return None
        return state
    return None


def quarantine(path: Path, reason: str, fallback: str = "scratch") -> Path:
    """Move a checkpoint that cannot be used aside (kept for inspection) with one warning."""
    aside = path.with_name(path.name + ".corrupt")
    os.replace(path, aside)
    log.warning(
        "safecli: warning: checkpoint %s cannot be used (%s); moved to %s, restarting from %s",
        path,
        reason,
        aside.name,
        fallback,
    )
    return aside


def _reason(e: BaseException) -> str:
    if isinstance(e, EOFError) or "zip archive" in str(e) or "central directory" in str(e):
        return "truncated or not a checkpoint"
    return "unreadable: " + type(e).__name__


def remove(path: Path) -> None:
    path.unlink(missing_ok=True)
    _prev(path).unlink(missing_ok=True)


def load_into(trainer, state: dict | None, path: Path, *keys: str) -> bool | None:
    """Load a saved trainer state: True if loaded, False if there was none, None if it did
    not fit (moved aside; the trainer may be half-loaded and must be rebuilt)."""
    if state is None:
        return False
    try:
        missing = [k for k in ("trainer", *keys) if k not in state]
        if missing:
            raise KeyError(missing[0])
        trainer.load_state_dict(state["trainer"])
    except Exception as e:  # noqa: BLE001 - loadable file, unusable content: same remedy
        quarantine(path, f"does not fit this trainer: {type(e).__name__}")
        return None
    return True
