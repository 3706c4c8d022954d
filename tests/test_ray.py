"""``--executor ray``: real Ray (a local instance, and a cluster joined by ``--address``),
giving the same table as the local executor, on SQLite and on PostgreSQL."""

# ruff: noqa: F811  (the fixtures imported from pg_fixtures are used as arguments)

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.pg_fixtures import (  # noqa: F401  (fixtures)
    PG_PASSWORD,
    REPO,
    SWEEP,
    cli_args,
    cli_env,
    invoke,
    metric_key_counts,
    pg_server,
    pg_url,
    reference_table,
    run_statuses,
    table1,
    write_config,
)

ray = pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[ray]')")
pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def ray_cluster():
    """A running Ray cluster (head node in this process) that the CLI joins by address."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ctx = ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
    )
    try:
        yield ctx.address_info
    finally:
        ray.shutdown()


def _sweep(db: str, tmp_path: Path, *extra: str, quiet: bool = True):
    cfg = write_config(tmp_path)
    return invoke(
        "run",
        *SWEEP,
        "--preset",
        "tiny",
        "--config",
        str(cfg),
        "--db",
        db,
        "--executor",
        "ray",
        *extra,
        *(["-q"] if quiet else []),
        SAFECLI_RESULTS=str(tmp_path / "results"),
        COLUMNS="200",
    )


def test_local_ray_instance_gives_the_local_executors_table(tmp_path, tmp_path_factory):
    expected = reference_table(tmp_path_factory.mktemp("ref"))
    db = f"sqlite:///{tmp_path / 'ray.db'}"
    res = _sweep(db, tmp_path, quiet=False)
    assert res.returncode == 0, res.stderr
    # the progress display: one bar per job, filled from the database, and the summary
    assert "continuum/dqn seeds [0, 1]" in res.stderr and "600/600" in res.stderr
    assert "continuum/two-dqn θ=0.9 seeds [0, 1]" in res.stderr
    assert "trained 4 run(s), skipped 0" in res.stderr
    assert table1(db, tmp_path / "rep") == expected
    assert all(n == 1 for n in metric_key_counts(db).values())


@pytest.mark.postgres
def test_ray_cluster_with_postgresql_gives_the_local_executors_table(
    pg_url, ray_cluster, tmp_path, tmp_path_factory
):
    expected = reference_table(tmp_path_factory.mktemp("ref"))
    res = _sweep(pg_url, tmp_path, "--address", ray_cluster["gcs_address"])
    assert res.returncode == 0, res.stderr
    assert table1(pg_url, tmp_path / "rep") == expected
    runs = run_statuses(pg_url)
    assert {status for _, status, _, _ in runs} == {"finished"}
    # the jobs ran in the cluster's worker processes (the run owners are host:pid) ...
    logs = Path(ray_cluster["session_dir"]) / "logs"
    worker_pids = {f.stem.rsplit("-", 1)[-1] for f in logs.glob("worker-*.out")}
    assert {owner.rsplit(":", 1)[-1] for *_, owner in runs} <= worker_pids
    # ... and nothing the cluster logged holds the password
    leaked = [f for f in logs.rglob("*") if f.is_file() and PG_PASSWORD.encode() in f.read_bytes()]
    assert not leaked


def test_unreachable_ray_address_is_one_clear_line_and_exit_2(tmp_path):
    res = _sweep(f"sqlite:///{tmp_path / 'x.db'}", tmp_path, "--address", "127.0.0.1:1")
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].startswith("safecli: error: cannot reach Ray at")
    assert "Traceback" not in res.stderr


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_stops_the_ray_tasks_and_the_rerun_resumes_exactly(
    signum, code, tmp_path, tmp_path_factory
):
    """Ctrl-C (or SIGTERM) to the whole process group while Ray tasks train: the command
    stops within seconds with its own exit code and one line, no task trains on, and the
    same command resumes to the uninterrupted table."""
    expected = reference_table(tmp_path_factory.mktemp("ref"), preset="long", long_steps=3000)
    cfg = write_config(tmp_path, long_steps=3000)
    db = tmp_path / "ray.db"
    args = [*SWEEP, "--preset", "long", "--config", str(cfg), "--db", f"sqlite:///{db}"]
    proc = subprocess.Popen(
        cli_args("run", *args, "--executor", "ray", "-q"), cwd=REPO, stderr=subprocess.PIPE,
        text=True, start_new_session=True, env=cli_env(SAFECLI_RESULTS=str(tmp_path / "r")),
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None:
            if any(status == "running" for _, status, _, _ in _statuses(db)):
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read()
        os.killpg(proc.pid, signum)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=60)
        stopped_in = time.monotonic() - t0
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == code, err
    assert stopped_in < 20, stopped_in
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    unfinished = [s for _, s, _, _ in _statuses(db) if s != "finished"]
    assert unfinished, "the interrupt came too late: every run had finished"
    steps = _steps(db)
    time.sleep(3)  # a task still training would write a checkpoint's metrics by now
    assert _steps(db) == steps
    again = invoke("run", *args, "--executor", "ray", "-q", SAFECLI_RESULTS=str(tmp_path / "r"))
    assert again.returncode == 0, again.stderr
    assert table1(f"sqlite:///{db}", tmp_path / "rep") == expected
    assert all(n == 1 for n in metric_key_counts(f"sqlite:///{db}").values())


def _statuses(db: Path) -> list:
    from sqlalchemy.exc import OperationalError

    try:  # the command makes the database and its tables first
        return run_statuses(f"sqlite:///{db}") if db.exists() else []
    except OperationalError:
        return []


def _steps(db: Path) -> int:
    import sqlite3

    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT count(*) FROM metrics").fetchone()[0]
    finally:
        con.close()
