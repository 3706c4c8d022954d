"""Faults injected into real sweeps: a worker SIGKILLed mid-job, the PostgreSQL server
stopped mid-sweep (briefly, and for good), and a database unreachable at the start.

Each must end in a retry or one clear message, leave the store consistent (exactly one
metrics row per (run, phase, step)), and let the next ``safecli run`` finish the sweep with
the numbers an uninterrupted sweep gives.
"""

# ruff: noqa: F811  (the fixtures imported from pg_fixtures are used as arguments)

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from tests.pg_fixtures import (  # noqa: F401  (fixtures)
    PG_PASSWORD,
    cli_popen,
    expected_metric_keys,
    invoke,
    kill_group,
    max_metric_step,
    metric_key_counts,
    own_pg_server,
    pg_server,
    pg_url,
    reference_table,
    run_statuses,
    table1,
    wait_for,
    write_config,
)

LONG_STEPS = 1500  # long enough to be caught mid-job, short enough for a test
DQN = ["--env", "continuum", "--algo", "dqn"]


def _args(tmp_path: Path, db: str, *extra: str) -> list[str]:
    cfg = write_config(tmp_path, long_steps=LONG_STEPS)
    return ["run", *DQN, "--preset", "long", "--config", str(cfg), "--db", db, *extra]


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    return dict(SAFECLI_RESULTS=str(tmp_path / "results"), COLUMNS="400", **extra)


def _expected(tmp_path_factory) -> list[dict]:
    return reference_table(tmp_path_factory.mktemp("ref"), "long", DQN, LONG_STEPS)


def _assert_complete_and_exact(db: str) -> None:
    """Both runs finished; each has every point once, and nothing else."""
    counts = metric_key_counts(db)
    assert counts and all(n == 1 for n in counts.values())
    want = expected_metric_keys(LONG_STEPS, 100, LONG_STEPS)
    by_run: dict[int, set] = {}
    for run_id, phase, step in counts:
        by_run.setdefault(run_id, set()).add((phase, step))
    assert len(by_run) == 2 and all(keys == want for keys in by_run.values())
    assert [status for _, status, _, _ in run_statuses(db)] == ["finished", "finished"]


def _wait_mid_job(db: str, proc) -> None:
    wait_for(
        lambda: max_metric_step(db) >= 200 or proc.poll() is not None,
        180,
        "the job to reach its second checkpoint",
        poll=0.1,
    )
    assert proc.poll() is None, "the job ended before the fault could be injected"
    assert max_metric_step(db) < LONG_STEPS


def _one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert "Traceback" not in stderr and PG_PASSWORD not in stderr
    return lines[-1]


# ---- SIGKILL ------------------------------------------------------------------------------
@pytest.mark.ray
def test_sigkilled_ray_worker_is_retried_and_the_sweep_completes(tmp_path, tmp_path_factory):
    pytest.importorskip("ray", reason="ray is not installed")
    expected = _expected(tmp_path_factory)
    db = f"sqlite:///{tmp_path / 'ray.db'}"
    proc = cli_popen(*_args(tmp_path, db, "--executor", "ray", "-q"), **_env(tmp_path))
    try:
        _wait_mid_job(db, proc)
        owners = {owner for _, status, _, owner in run_statuses(db) if status == "running"}
        assert len(owners) == 1  # one task holds both seeds
        worker_pid = int(owners.pop().rsplit(":", 1)[1])
        assert worker_pid != proc.pid
        os.kill(worker_pid, signal.SIGKILL)  # the Ray worker process, not the command
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            kill_group(proc)
    assert proc.returncode == 0, err  # Ray ran the task again; it resumed the runs
    _assert_complete_and_exact(db)
    assert table1(db, tmp_path / "rep") == expected


@pytest.mark.postgres
def test_sigkilled_command_on_postgresql_resumes_on_the_next_run(
    pg_url, tmp_path, tmp_path_factory
):
    expected = _expected(tmp_path_factory)
    proc = cli_popen(*_args(tmp_path, pg_url, "-q"), **_env(tmp_path))
    _wait_mid_job(pg_url, proc)
    kill_group(proc)
    shown = json.loads(invoke("status", "--json", "--db", pg_url).stdout)
    assert {r["status"] for r in shown["runs"]} == {"interrupted"}
    again = invoke(*_args(tmp_path, pg_url, "-q"), **_env(tmp_path))
    assert again.returncode == 0, again.stderr
    _assert_complete_and_exact(pg_url)
    assert table1(pg_url, tmp_path / "rep") == expected


# ---- the PostgreSQL server stopped mid-sweep -----------------------------------------------
@pytest.mark.postgres
def test_brief_server_outage_mid_job_is_ridden_out_by_retries(
    own_pg_server, tmp_path, tmp_path_factory
):
    expected = _expected(tmp_path_factory)
    db = own_pg_server.new_database()
    proc = cli_popen(*_args(tmp_path, db, "-q"), **_env(tmp_path))
    try:
        _wait_mid_job(db, proc)
        own_pg_server.stop()
        time.sleep(3.0)
        own_pg_server.start()
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            kill_group(proc)
    assert proc.returncode == 0, err
    assert "unavailable, retrying" in err and PG_PASSWORD not in err  # it did meet the outage
    _assert_complete_and_exact(db)
    assert table1(db, tmp_path / "rep") == expected


@pytest.mark.postgres
def test_long_server_outage_fails_the_job_clearly_and_the_next_run_completes(
    own_pg_server, tmp_path, tmp_path_factory
):
    expected = _expected(tmp_path_factory)
    db = own_pg_server.new_database()
    env = _env(tmp_path, SAFECLI_DB_RETRY_SECONDS="2")
    proc = cli_popen(*_args(tmp_path, db, "-q"), **env)
    try:
        _wait_mid_job(db, proc)
        own_pg_server.stop()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            kill_group(proc)
        own_pg_server.start()
    assert proc.returncode == 1
    last = _one_error_line(err)
    assert last.startswith("failed: continuum/dqn seeds [0, 1]: StoreError: database ")
    assert "postgres:***@127.0.0.1" in last and "unavailable" in last
    shown = json.loads(invoke("status", "--json", "--db", db).stdout)
    assert {r["status"] for r in shown["runs"]} == {"interrupted"}
    again = invoke(*_args(tmp_path, db, "-q"), **_env(tmp_path))
    assert again.returncode == 0, again.stderr
    _assert_complete_and_exact(db)
    assert table1(db, tmp_path / "rep") == expected


# ---- unreachable at the start ----------------------------------------------------------------
@pytest.mark.postgres
def test_stopped_server_at_start_is_one_line_exit_2_for_every_command(own_pg_server, tmp_path):
    db = own_pg_server.new_database()
    own_pg_server.stop()
    commands = [
        _args(tmp_path, db),
        _args(tmp_path, db, "--executor", "ray"),
        ["status", "--db", db],
        ["report", "table1", "--out", str(tmp_path / "rep"), "--db", db],
    ]
    for args in commands:
        res = invoke(*args, **_env(tmp_path))
        assert res.returncode == 2, (args, res.stderr)
        line = _one_error_line(res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert line.startswith("safecli: error: cannot reach database postgresql+psycopg://")
        assert "postgres:***@127.0.0.1" in line and "Connection refused" in line
    assert not (tmp_path / "results").exists()


def test_sqlite_file_in_an_impossible_place_is_one_line_exit_2(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    res = invoke(*_args(tmp_path, f"sqlite:///{blocker / 'sub' / 'x.db'}"), **_env(tmp_path))
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1
    assert res.stderr.startswith("safecli: error: --db: the database's folder ")
    assert "is a file" in res.stderr
