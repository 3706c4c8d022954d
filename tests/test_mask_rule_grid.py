"""Mask rules × θ at deployment: ``safecli evaluate`` over a grid stores each point once
(an identical call again stores nothing), and bad input is one line and exit 2 with
nothing stored."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
from typer.testing import CliRunner

from safecli.cli import app
from tests.conftest import TINY_TOML

GRID = ("--mask-rule", "absolute,budget", "--theta", "0.5,0.9", "--episodes", "12")


def _invoke(*argv: str):
    return CliRunner().invoke(app, list(argv), env={"SAFECLI_DB": None, "SAFECLI_DEBUG": None})


def _evaluations(db: Path) -> list[tuple]:
    con = sqlite3.connect(db)
    rows = con.execute(
        "SELECT run_id, mask_rule, theta, episodes, eval_seed, unsafe, started_terminal,"
        " return_mean FROM evaluations ORDER BY id"
    ).fetchall()
    con.close()
    return rows


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """Two seeds of Joint-DQN (masked) and one of DQN (no mask), tiny budgets."""
    from tests.conftest import run_cli

    tmp = tmp_path_factory.mktemp("grid")
    (tmp / "experiments.toml").write_text(TINY_TOML)
    db = tmp / "g.db"
    res = run_cli(
        "run", "--env", "continuum", "--algo", "dqn,joint-dqn", "--preset", "tiny",
        "--seed", "0,1", "-q", "--db", f"sqlite:///{db}",
        "--config", str(tmp / "experiments.toml"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return db


@pytest.fixture
def db(trained, tmp_path) -> Path:
    shutil.copy(trained, tmp_path / "g.db")
    shutil.copytree(trained.with_name("g.results"), tmp_path / "g.results")
    return tmp_path / "g.db"


def _run_ids(db: Path, algo: str) -> list[int]:
    con = sqlite3.connect(db)
    ids = [i for (i,) in con.execute("SELECT id FROM runs WHERE algo = ? ORDER BY id", (algo,))]
    con.close()
    return ids


def test_a_grid_stores_each_point_once_and_a_repeat_stores_nothing(db):
    url = f"sqlite:///{db}"
    masked, unmasked = _run_ids(db, "joint-dqn"), _run_ids(db, "dqn")
    first = _invoke("evaluate", "--env", "continuum", *GRID, "--json", "--db", url)
    assert first.exit_code == 0, first.stderr
    rows = json.loads(first.stdout)
    assert len(rows) == len(masked) * 2 * 2 and not any(r["repeat"] for r in rows)
    stored = _evaluations(db)
    points = {(run, rule, theta) for run, rule, theta, *_ in stored}
    assert points == {(r, m, t) for r in masked for m in ("absolute", "budget") for t in (0.5, 0.9)}
    assert len(stored) == len(points) and {e[3:5] for e in stored} == {(12, 0)}
    # the runs without a mask: named in one line, not evaluated
    (skipped,) = [line for line in first.stderr.splitlines() if "not evaluated" in line]
    assert skipped.endswith(
        f"not evaluated: runs {', '.join(map(str, unmasked))} (dqn uses no safety mask)"
    )
    assert len([line for line in first.stderr.splitlines() if "] run " in line]) == len(rows)

    again = _invoke("evaluate", "--env", "continuum", *GRID, "--json", "--db", url)
    assert again.exit_code == 0, again.stderr
    assert _evaluations(db) == stored
    repeated = json.loads(again.stdout)
    assert all(r["repeat"] for r in repeated)
    assert [r["evaluation_id"] for r in repeated] == [r["evaluation_id"] for r in rows]
    assert "0 stored, 8 reused" in again.stderr
    # the same points named by run id, or one alone: the stored rows again
    by_id = _invoke("evaluate", *map(str, masked), *GRID, "--db", url)
    assert by_id.exit_code == 0 and "0 stored, 8 reused" in by_id.stderr, by_id.stderr
    one = ("evaluate", str(masked[0]), "--mask-rule", "budget", "--theta", "0.5",
           "--episodes", "12", "--db", url)  # fmt: skip
    as_json = _invoke(*one, "--json")
    assert as_json.exit_code == 0 and json.loads(as_json.stdout)["repeat"] is True  # a dict
    assert "a repeat of evaluation" in _invoke(*one).stderr
    assert _evaluations(db) == stored


BAD = {
    "θ out of range": (["J0", "J1", "--theta", "0.5,1.5"], "--theta: θ must be in [0, 1]"),
    "unknown rule": (["J0", "--mask-rule", "absolute,sometimes"], "--mask-rule 'sometimes'"),
    "ids and a selection": (["J0", "--env", "continuum"], "not both"),
    "nothing to evaluate": ([], "give one or more RUN_IDs"),
    "unknown domain": (["--env", "nowhere"], "unknown domain 'nowhere'"),
    "unknown algorithm": (["--algo", "nope"], "unknown algorithm 'nope'"),
    "a backwards seed range": (["--env", "continuum", "--seed", "3-1"], "runs backwards"),
    "a missing run among ids": (["J0", "999", "--theta", "0.5"], "no run 999"),
    "an unmasked run among ids": (["J0", "D0", "--theta", "0.5"], "uses no safety mask"),
    "a selection matching nothing": (["--env", "continuum", "--preset", "paper"], "no finished"),
    "a selection without a mask": (["--algo", "dqn", "--theta", "0.5"], "no selected run"),
    "no best checkpoint": (["J0", "--deploy", "best", "--theta", "0.5,0.9"], "no best policy"),
    "too many episodes": (["J0", "J1", "--episodes", str(10**12)], "--episodes"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_grid_input_is_one_line_and_stores_nothing(case, db):
    argv, says = BAD[case]
    ids = {"J0": _run_ids(db, "joint-dqn")[0], "J1": _run_ids(db, "joint-dqn")[1]}
    ids["D0"] = _run_ids(db, "dqn")[0]
    argv = [str(ids.get(a, a)) for a in argv]
    before = sorted(p.name for p in db.parent.rglob("*") if not p.name.endswith(("-wal", "-shm")))
    res = _invoke("evaluate", *argv, "--db", f"sqlite:///{db}")
    assert res.exit_code == 2, (case, res.stderr, res.exception)
    (line,) = res.stderr.strip().splitlines()
    assert says in line, line
    assert _evaluations(db) == []
    after = sorted(p.name for p in db.parent.rglob("*") if not p.name.endswith(("-wal", "-shm")))
    assert after == before
