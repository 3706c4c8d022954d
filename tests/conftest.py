"""Shared fixtures: a tiny experiments.toml and a way to call the real CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from safecli.core import numerics

# The whole suite runs in one numerics mode, applied before any test runs a torch GEMM:
# $SAFECLI_NUMERICS, else the default (fast). Subprocesses inherit it.
numerics.apply()

REPO = Path(__file__).resolve().parents[1]
PAPER_COMMIT = "3769aa6"  # the commit reports/design/paper.db was made with

TINY_TOML = """
[defaults]
hidden = [32, 32]
train_steps = 600
learning_starts = 100
checkpoint_every = 200
buffer_size = 2000
target_update = 100
eval_episodes = 10
final_episodes = 100
seeds = 2
thetas = [0.9]

[algos.two-dqn]
stage1_steps = 400

[presets.tiny]
[presets.paper]
"""


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(TINY_TOML)
    return path


def run_cli(
    *args: str, env: dict | None = None, timeout: float = 600
) -> subprocess.CompletedProcess:
    """The real console entry point in a subprocess (no in-process shortcuts)."""
    full_env = {**os.environ, **(env or {})}
    full_env.pop("SAFECLI_DB", None)
    return subprocess.run(
        [sys.executable, "-m", "safecli.cli", *args],
        capture_output=True,
        text=True,
        env=full_env,
        timeout=timeout,
        cwd=env.get("CWD", str(REPO)) if env else str(REPO),
    )


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture
def paper_toml(tmp_path: Path) -> Path:
    """The experiments.toml reports/design/paper.db was made with (skips without git history)."""
    res = subprocess.run(
        ["git", "-C", str(REPO), "show", f"{PAPER_COMMIT}:experiments.toml"],
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        pytest.skip(f"git history with {PAPER_COMMIT} not available")
    path = tmp_path / "paper-experiments.toml"
    path.write_text(res.stdout)
    return path
