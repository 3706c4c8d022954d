"""What is recorded with every run so its numbers can be traced: code, versions, host."""

from __future__ import annotations

import functools
import platform
import socket
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = ("safecli", "numpy", "torch", "gymnasium", "sqlalchemy", "pandas", "scipy")


def _git(*args: str) -> str | None:
    repo = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def collect() -> dict:
    from safecli.core import numerics

    fixed = _fixed()
    # Flat strings beside the package versions: what decides the CPU's rounding. Read on
    # every call, not cached: the numerics mode is applied when a process starts training.
    versions = {**fixed["versions"], **numerics.provenance()}
    return {**fixed, "versions": versions}


@functools.cache
def _fixed() -> dict:
    """What cannot change while the process runs: versions, commit, host (read once)."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "git_commit": commit,
        "git_dirty": None if status is None else bool(status),
        "versions": versions,
        "host": f"{socket.gethostname()} ({platform.machine()}, {platform.system()})",
    }
