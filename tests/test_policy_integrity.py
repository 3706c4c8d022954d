"""A kept policy file is checked before it is used: it must read as a policy, name the run
it is used for and match its manifest's checksum. Damage or another run's file is one line
naming the file, exit 1 (a fault: not 130, not 0), and no evaluation row is stored. Files
kept before manifests existed still load, their identity checked the same way."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safecli.runner import policies
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def kept(tmp_path_factory):
    """A DQN run (1) and a Two-DQN run (2), finished, with their kept policies."""
    from tests.conftest import TINY_TOML

    tmp = tmp_path_factory.mktemp("kept")
    (tmp / "experiments.toml").write_text(TINY_TOML)
    db = tmp / "k.db"
    res = run_cli(
        "run", "--env", "continuum", "--algo", "dqn,two-dqn", "--preset", "tiny",
        "--seed", "0", "-q", "--db", f"sqlite:///{db}", "--config", str(tmp / "experiments.toml"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return db


def _copy(kept: Path, tmp_path: Path) -> Path:
    shutil.copy(kept, tmp_path / "k.db")
    shutil.copytree(kept.with_name("k.results"), tmp_path / "k.results")
    return tmp_path / "k.db"


def _evaluations(db: Path) -> int:
    return sqlite3.connect(db).execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]


def _damage(how: str, path: Path) -> None:
    data = path.read_bytes()
    if how == "empty":
        path.write_bytes(b"")
    elif how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "random":
        path.write_bytes(bytes(range(256)) * 40)
    elif how == "another run's":
        shutil.copy(path.with_name("run-2.pt"), path)
    elif how == "tensor changed":
        state = torch.load(path, weights_only=True)
        state["q"]["flat"][0] += 1.0  # the manifest's checksum is left as it was
        torch.save(state, path)
    elif how == "manifest of another run":
        shutil.copy(
            policies.manifest_path(path.with_name("run-2.pt")), policies.manifest_path(path)
        )


@pytest.mark.parametrize(
    "how",
    ["empty", "truncated", "random", "another run's", "tensor changed", "manifest of another run"],
)
def test_a_damaged_or_foreign_policy_file_is_a_one_line_fault(how, kept, tmp_path):
    db = _copy(kept, tmp_path)
    path = policies.policy_path(tmp_path / "k.results", 1)
    _damage(how, path)
    res = run_cli("evaluate", "1", "--episodes", "3", "--db", f"sqlite:///{db}")
    assert res.returncode == 1, (how, res.stderr)
    (line,) = res.stderr.strip().splitlines()
    assert str(path) in line and "weights_only" not in line, line
    assert _evaluations(db) == 0


def test_a_file_kept_before_manifests_still_loads_and_is_checked(kept, tmp_path):
    db = _copy(kept, tmp_path)
    results = tmp_path / "k.results"
    for run_id in (1, 2):  # as an older safecli kept them: no manifest
        policies.manifest_path(policies.policy_path(results, run_id)).unlink()
    ok = run_cli("evaluate", "1", "--episodes", "3", "--db", f"sqlite:///{db}")
    assert ok.returncode == 0, ok.stderr
    shutil.copy(policies.policy_path(results, 2), policies.policy_path(results, 1))
    bad = run_cli("evaluate", "1", "--episodes", "3", "--db", f"sqlite:///{db}")
    assert bad.returncode == 1 and "belongs to run 2" in bad.stderr, bad.stderr
    assert _evaluations(db) == 1


def test_the_manifest_names_the_run_and_the_file_is_as_before(kept):
    path = policies.policy_path(kept.with_name("k.results"), 2)
    record = json.loads(policies.manifest_path(path).read_text())
    state = torch.load(path, weights_only=True)
    meta = json.loads(state["spec_json"])
    assert record["run_id"] == 2 and record["algo"] == "two-dqn"
    assert record["config_hash"] == meta["config_hash"]
    assert record["sha256"] == policies.file_digest(path)
    assert state["format"] == 1 and "manifest" not in state  # the file's content unchanged


def _state(flat: list[float], algo: str = "dqn") -> dict:
    meta = {"run_id": 7, "algo": algo, "config_hash": "abc", "theta": None}
    net = {"flat": torch.tensor(flat), "in_dim": 1, "hidden": [], "out_dim": 1,
           "sigmoid": False, "dueling": False}  # fmt: skip
    return {"format": policies.FORMAT, "spec_json": json.dumps(meta), "q": net,
            "p_safe": None, "mask": None}  # fmt: skip


finite = st.floats(allow_nan=False, allow_infinity=False, width=32)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(flat=st.lists(finite, min_size=1, max_size=8), data=st.data())
def test_any_change_to_a_saved_tensor_is_caught(flat, data, tmp_path):
    path = tmp_path / "run-7.pt"
    policies.save(path, _state(flat))
    policies.read_state(path, {"run_id": 7, "algo": "dqn"})  # as saved: accepted
    i = data.draw(st.integers(0, len(flat) - 1))
    changed = data.draw(finite.filter(lambda v: torch.tensor(v) != torch.tensor(flat[i])))
    state = torch.load(path, weights_only=True)
    state["q"]["flat"][i] = changed
    torch.save(state, path)
    with pytest.raises(policies.PolicyFileError, match="checksum"):
        policies.read_state(path)


def test_a_file_expected_for_another_run_is_refused(tmp_path):
    path = tmp_path / "run-7.pt"
    policies.save(path, _state([1.0]))
    with pytest.raises(policies.PolicyFileError, match="belongs to run 7"):
        policies.read_state(path, {"run_id": 8, "algo": "dqn", "config_hash": "abc"})
    with pytest.raises(policies.PolicyFileError, match="belongs to run 7"):
        policies.read_state(path, {"run_id": 7, "algo": "two-dqn"})
