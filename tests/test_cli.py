"""The CLI end to end: a run, its table, idempotent re-runs, resume after kill -9, and
bad input rejected with one line and exit code 2."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO, TINY_TOML, run_cli


def _db(tmp_path: Path, name: str = "r.db") -> str:
    return f"sqlite:///{tmp_path / name}"


def _tiny_run(config: Path, algo: str) -> tuple[str, ...]:
    """``run`` of one algorithm on Continuum World with the ``tiny`` preset of ``config``."""
    return (
        "run",
        "--env",
        "continuum",
        "--preset",
        "tiny",
        "--algo",
        algo,
        "--config",
        f"{config}",
    )


def _count(db_file: Path, sql: str) -> int:
    with sqlite3.connect(db_file) as c:
        return c.execute(sql).fetchone()[0]


def test_run_then_report_shows_the_row(tmp_path, tiny_config):
    db = _db(tmp_path)
    r = run_cli(*_tiny_run(tiny_config, "dqn"), "--db", db, "-q")
    assert r.returncode == 0, r.stderr
    t = run_cli("report", "table1", "--db", db, "--out", str(tmp_path / "rep"))
    assert t.returncode == 0, t.stderr
    assert "| Continuum World |" in t.stdout and "(2×100)" in t.stdout
    j = run_cli("report", "table1", "--format", "json", "--db", db, "--out", str(tmp_path / "rep"))
    import json

    rows = json.loads(j.stdout)
    assert rows[0]["env"] == "continuum" and rows[0]["seeds"] == 2 and rows[0]["episodes"] == 200


def test_same_command_again_trains_nothing_and_adds_no_rows(tmp_path, tiny_config):
    db = _db(tmp_path)
    args = (*_tiny_run(tiny_config, "dqn"), "--db", db)
    assert run_cli(*args).returncode == 0
    before = _count(tmp_path / "r.db", "select count(*) from metrics")
    again = run_cli(*args)
    assert again.returncode == 0
    assert "trained 0 run(s)" in again.stderr
    assert _count(tmp_path / "r.db", "select count(*) from metrics") == before
    assert _count(tmp_path / "r.db", "select count(*) from runs") == 2


def _final_rows(db_file: Path):
    with sqlite3.connect(db_file) as c:
        return c.execute(
            "select r.seed, m.episodes, m.goal, m.unsafe, m.timeout, m.return_mean "
            "from metrics m join runs r on r.id = m.run_id where m.phase = 'final' order by r.seed"
        ).fetchall()


def test_kill_9_then_resume_matches_uninterrupted_run(tmp_path):
    config = tmp_path / "experiments.toml"
    config.write_text(TINY_TOML.replace("train_steps = 600", "train_steps = 3000"))
    args = [*_tiny_run(config, "two-dqn"), "-q"]
    ref = run_cli(*args, "--db", _db(tmp_path, "ref.db"))
    assert ref.returncode == 0, ref.stderr

    db_file = tmp_path / "k.db"
    proc = subprocess.Popen(
        [sys.executable, "-m", "safecli.cli", *args, "--db", f"sqlite:///{db_file}"],
        cwd=REPO,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline:
        if db_file.exists():
            try:
                if _count(db_file, "select count(*) from metrics where phase='train'") >= 6:
                    break
            except sqlite3.OperationalError:
                pass
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _count(db_file, "select count(*) from metrics where phase='final'") == 0

    resumed = run_cli(*args, "--db", f"sqlite:///{db_file}")
    assert resumed.returncode == 0, resumed.stderr
    dup = _count(
        db_file,
        "select count(*) from (select run_id, phase, step, count(*) c "
        "from metrics group by 1, 2, 3 having c > 1)",
    )
    assert dup == 0
    assert _count(db_file, "select count(*) from metrics") == _count(
        tmp_path / "ref.db", "select count(*) from metrics"
    )
    assert _final_rows(db_file) == _final_rows(tmp_path / "ref.db")


@pytest.mark.parametrize(
    "args,needle",
    [
        (["run", "--env", "mars", "--algo", "dqn"], "unknown domain"),
        (["run", "--env", "continuum", "--algo", "sac"], "unknown algorithm"),
        (["run", "--env", "continuum", "--algo", "two-dqn", "--theta", "1.5"], "θ must be in"),
        (["run", "--env", "continuum", "--algo", "dqn", "--theta", "-0.1"], "θ must be in"),
        (["run", "--env", "continuum", "--algo", "dqn", "--preset", "nope"], "unknown preset"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, tiny_config, args, needle):
    db_file = tmp_path / "bad.db"
    r = run_cli(*args, "--config", str(tiny_config), "--db", f"sqlite:///{db_file}")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not db_file.exists()


def test_malformed_experiments_toml_is_rejected(tmp_path):
    bad = tmp_path / "experiments.toml"
    bad.write_text("[defaults]\nbatch_size = 'x'\n[presets.tiny]\n")
    r = run_cli(*_tiny_run(bad, "dqn"), "--db", f"sqlite:///{tmp_path / 'x.db'}")
    assert r.returncode == 2 and "batch_size" in r.stderr and "experiments.toml" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.db").exists()


def test_unreachable_database_is_one_line_exit_2(tiny_config):
    pytest.importorskip("psycopg")  # without the driver the error is about the driver
    r = run_cli(
        *_tiny_run(tiny_config, "dqn"), "--db", "postgresql+psycopg://u:hunter2@127.0.0.1:9/none"
    )
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot reach database" in r.stderr
    assert "hunter2" not in r.stderr and "Traceback" not in r.stderr


def test_envs_and_algos_list_json(cli):
    import json

    envs = json.loads(cli("envs", "--json").stdout)
    assert any(
        e["name"] == "continuum" and e["gym_id"] == "safecli/ContinuumWorld-v0" for e in envs
    )
    algos = {a["name"] for a in json.loads(cli("algos", "--json").stdout)}
    assert {"dqn", "two-dqn", "joint-dqn", "vi-dqn"} <= algos


def test_status_on_missing_database_is_clear(tmp_path, cli):
    r = cli("status", "--db", f"sqlite:///{tmp_path / 'none.db'}")
    assert r.returncode == 2 and "no database" in r.stderr


def test_db_upgrade_json_names_the_revisions(tmp_path, cli):
    import json

    from safecli.store.engine import make_engine

    db = _db(tmp_path, "new.db")
    make_engine(db).dispose()  # `db upgrade` never creates a database: make one first
    first = cli("db", "upgrade", "--db", db, "--json")
    assert first.returncode == 0, first.stderr
    made = json.loads(first.stdout)
    again = json.loads(cli("db", "upgrade", "--db", db, "--json").stdout)
    assert made["after"] == again["before"] == again["after"] and again["backup"] is None
