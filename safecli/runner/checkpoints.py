"""Resumable state on disk: written atomically, loaded with ``weights_only=True``.

``weights_only`` loading accepts tensors, numbers, strings and containers only, so a
tampered checkpoint file cannot run code when it is read back. Every file carries
``FORMAT``; a file written in another layout (an older safecli) is treated as absent, so
the run starts that part afresh instead of failing on a missing key.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import torch

FORMAT = 2  # bump when the layout of a trainer's state changes (2: packed replay rows)
log = logging.getLogger(__name__)


def save_atomic(path: Path, state: dict) -> None:
    """Write to a temporary name, fsync, then rename: a kill leaves the old file intact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save({**state, "format": FORMAT}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load(path: Path) -> dict | None:
    """The state saved at ``path``; None if there is none or it has another format."""
    if not path.exists():
        return None
    state = torch.load(path, weights_only=True)
    if state.get("format") != FORMAT:
        log.warning("ignoring %s: written in an older checkpoint format", path)
        return None
    return state


def remove(path: Path) -> None:
    path.unlink(missing_ok=True)
