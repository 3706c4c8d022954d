"""Resumable state on disk: written atomically, loaded with ``weights_only=True``.

``weights_only`` loading accepts tensors, numbers, strings and containers only, so a
tampered checkpoint file cannot run code when it is read back.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch


def save_atomic(path: Path, state: dict) -> None:
    """Write to a temporary name, fsync, then rename: a kill leaves the old file intact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load(path: Path) -> dict | None:
    if not path.exists():
        return None
    return torch.load(path, weights_only=True)


def remove(path: Path) -> None:
    path.unlink(missing_ok=True)
