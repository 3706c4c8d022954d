"""Faults that must never lose work silently: a damaged checkpoint, a database file deleted
or replaced mid-run, another application's database, a full disk, an error that waiting
cannot heal, a run taken over by another worker, Ctrl-C / SIGTERM with queued jobs, and a
worker killed by the OS.

In-process where the fault can be injected from a thread (fast); the real CLI in a
subprocess where signals and worker processes are the point.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import threading
import time
from datetime import timedelta
from pathlib import Path

import pytest
import torch
from sqlalchemy.exc import OperationalError
from typer.testing import CliRunner

from safecli.cli import app
from safecli.config import expand_runs, load_experiments
from safecli.runner import checkpoints
from safecli.runner.job import Job, checkpoint_path, run_job
from safecli.store import runs as store
from safecli.store.engine import StoreError, make_engine
from safecli.store.retry import retrying
from tests.pg_fixtures import cli_args, cli_env, kill_group, run_statuses, wait_for

TOML = """
[defaults]
hidden = [16]
train_steps = {steps}
learning_starts = 50
checkpoint_every = 100
buffer_size = 1000
target_update = 100
eval_episodes = 5
final_episodes = 20
seeds = 1
thetas = [0.9, 0.95]

[presets.tiny]
"""


def _config(tmp_path: Path, steps: int = 300) -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(TOML.format(steps=steps))
    return path


def _job(tmp_path: Path, steps: int = 300, algo: str = "dqn") -> Job:
    exp = load_experiments(_config(tmp_path, steps))
    (spec,) = expand_runs(exp, ["continuum"], [algo], "tiny", [0.9])
    return Job(spec, (0,), f"sqlite:///{tmp_path / 'r.db'}", str(tmp_path / "results"))


def _final_rows(db: str) -> list[tuple]:
    con = sqlite3.connect(db.removeprefix("sqlite:///"))
    try:
        return con.execute(
            "SELECT phase, step, goal, unsafe, timeout, return_mean FROM metrics "
            "ORDER BY phase, step"
        ).fetchall()
    finally:
        con.close()


def _status(db: str) -> list[str]:
    try:
        return [status for _, status, _, _ in run_statuses(db)]
    except OperationalError:  # no runs table yet
        return []


# ---- corrupt checkpoints -------------------------------------------------------------------
@pytest.fixture(scope="module")
def clean_rows(tmp_path_factory) -> list[tuple]:
    tmp = tmp_path_factory.mktemp("clean")
    job = _job(tmp)
    assert run_job(job).error is None
    return _final_rows(job.db_url)


@pytest.mark.parametrize("damage", ["zero-byte", "truncated", "random-bytes", "wrong-content"])
def test_a_damaged_checkpoint_is_moved_aside_and_the_run_starts_over(
    damage, tmp_path, clean_rows, caplog
):
    job = _job(tmp_path)
    path = checkpoint_path(job.results_dir, job.spec.config_hash, [0])
    path.parent.mkdir(parents=True)
    if damage == "zero-byte":
        path.write_bytes(b"")
    elif damage == "random-bytes":
        path.write_bytes(os.urandom(4096))
    elif damage == "truncated":
        checkpoints.save_atomic(path, {"trainer": {"x": torch.zeros(1000)}})
        path.write_bytes(path.read_bytes()[:700])
    else:  # a loadable file of the right format that is not this trainer's state
        checkpoints.save_atomic(path, {"trainer": {"nonsense": torch.zeros(3)}})
    outcome = run_job(job)
    assert outcome.error is None and outcome.trained_seeds == [0]
    warnings = [r.getMessage() for r in caplog.records if "checkpoint" in r.getMessage()]
    assert len(warnings) == 1 and str(path) in warnings[0] and "moved to" in warnings[0]
    assert "weights_only" not in warnings[0]
    assert path.with_name(path.name + ".corrupt").exists()  # kept for a look, out of the way
    assert _status(job.db_url) == ["finished"]
    assert _final_rows(job.db_url) == clean_rows  # the same numbers as a clean run


def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_one(tmp_path, caplog):
    path = tmp_path / "ck.pt"
    checkpoints.save_atomic(path, {"trainer": {"step": torch.tensor(1)}})
    checkpoints.save_atomic(path, {"trainer": {"step": torch.tensor(2)}})
    path.write_bytes(path.read_bytes()[:100])
    state = checkpoints.load(path)
    assert int(state["trainer"]["step"]) == 1
    assert "restarting from the previous checkpoint" in caplog.text


# ---- the SQLite file deleted or replaced mid-run --------------------------------------------
def _when_step(db: str, step: int, action) -> threading.Thread:
    def watch():
        wait_for(lambda: _max_step(db) >= step, 120, f"step {step}", poll=0.05)
        action()

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


def _max_step(db: str) -> int:
    try:
        con = sqlite3.connect(db.removeprefix("sqlite:///"), timeout=5)
        try:
            return con.execute("SELECT coalesce(max(step), 0) FROM metrics").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


@pytest.mark.parametrize("how", ["deleted", "replaced"])
def test_a_database_file_gone_mid_run_fails_the_job_loudly(how, tmp_path):
    job = _job(tmp_path, steps=1500)
    file = Path(job.db_url.removeprefix("sqlite:///"))

    def swap():
        for p in file.parent.glob(file.name + "*"):
            p.unlink()
        if how == "replaced":
            sqlite3.connect(file).close()

    watcher = _when_step(job.db_url, 200, swap)
    outcome = run_job(job)
    watcher.join()
    assert outcome.error and f"database file {file} was {how} during the run" in outcome.error
    assert not checkpoint_path(job.results_dir, job.spec.config_hash, [0]).exists()


# ---- another application's database -------------------------------------------------------
def test_a_foreign_database_is_refused_before_anything_is_written(tmp_path):
    file = tmp_path / "other.db"
    con = sqlite3.connect(file)
    con.execute("CREATE TABLE runs (id INTEGER PRIMARY KEY, name TEXT)")
    con.execute("CREATE TABLE invoices (id INTEGER PRIMARY KEY)")
    con.execute("INSERT INTO runs (name) VALUES ('theirs')")
    con.commit()
    con.close()
    before = file.read_bytes()
    db = f"sqlite:///{file}"
    run = ["run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny"]
    for args in ([*run, "--config", str(_config(tmp_path))], ["status"]):
        res = CliRunner().invoke(app, [*args, "--db", db], env={"SAFECLI_DB": None})
        assert res.exit_code == 2, res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert "tables safecli did not make (invoices)" in line
    assert file.read_bytes() == before
    # A table of safecli's name that is someone else's is refused too.
    os.remove(file)
    con = sqlite3.connect(file)
    con.execute("CREATE TABLE runs (id INTEGER PRIMARY KEY, name TEXT)")
    con.close()
    with pytest.raises(StoreError, match="table 'runs' is not safecli's"):
        make_engine(f"sqlite:///{file}")
    # An empty SQLite file is an empty database: taken.
    empty = tmp_path / "empty.db"
    sqlite3.connect(empty).close()
    make_engine(f"sqlite:///{empty}").dispose()


# ---- a full disk; errors that waiting cannot heal ------------------------------------------
def test_a_full_disk_names_enospc_and_leaves_no_temporary_file(tmp_path):
    job = _job(tmp_path)
    path = checkpoint_path(job.results_dir, job.spec.config_hash, [0])
    path.parent.mkdir(parents=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    os.symlink("/dev/full", tmp)  # every write to it fails with ENOSPC, as on a full disk
    t0 = time.monotonic()
    outcome = run_job(job)
    assert time.monotonic() - t0 < 30  # reported at once, not retried
    assert "No space left on device (ENOSPC)" in outcome.error and str(path) in outcome.error
    assert not list(path.parent.glob("*.tmp*"))
    assert _status(job.db_url) == ["failed"]


def test_only_healable_database_errors_are_retried(monkeypatch):
    monkeypatch.setenv("SAFECLI_DB_RETRY_SECONDS", "2")
    from sqlalchemy import create_engine

    engine = create_engine("sqlite://")
    tries = []

    @retrying
    def call(engine, message):
        tries.append(message)
        raise OperationalError("UPDATE runs", {}, Exception(message))

    for message in (
        "attempt to write a readonly database",
        "database or disk is full",
        "no such table: runs",
    ):
        tries.clear()
        with pytest.raises(StoreError, match=message):
            call(engine, message)
        assert len(tries) == 1
    tries.clear()
    with pytest.raises(StoreError, match="unavailable"):
        call(engine, "database is locked")
    assert len(tries) > 1


# ---- two owners of one run ------------------------------------------------------------------
def test_an_owner_that_lost_its_claim_stops_and_leaves_the_run_alone(tmp_path):
    job = _job(tmp_path, steps=3000)
    engine = make_engine(job.db_url)

    def take_over():
        # Another worker sees the owner's heartbeat as past the timeout (here: a timeout
        # shorter than any heartbeat's age) and takes the run through the ordinary claim.
        saved, store.STALE_AFTER = store.STALE_AFTER, timedelta(seconds=-1)
        try:
            assert store.claim_runs(engine, [1], owner="elsewhere:1") == [1]
        finally:
            store.STALE_AFTER = saved

    watcher = _when_step(job.db_url, 200, take_over)
    outcome = run_job(job)
    watcher.join()
    assert outcome.error and "lost the claim" in outcome.error and "elsewhere:1" in outcome.error
    assert outcome.trained_seeds == []
    ((_, status, _, owner),) = run_statuses(job.db_url)
    assert (status, owner) == ("running", "elsewhere:1")  # not failed, not finished, theirs
    assert _max_step(job.db_url) < 3000
    engine.dispose()


# ---- interrupts and a worker killed by the OS (the real CLI) --------------------------------
def _popen(*args: str, **env: str) -> subprocess.Popen:
    """The real CLI in its own process group, with SIGINT at its default even when this
    test runs in the background (where the shell starts everything with SIGINT ignored)."""
    return subprocess.Popen(
        cli_args(*args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(**env),
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _sweep(tmp_path: Path, steps: int) -> list[str]:
    # dqn + joint-dqn (2 θ) + two-dqn (2 θ): five jobs for two workers, three of them queued.
    return [
        "run",
        "--env",
        "continuum",
        "--algo",
        "dqn,joint-dqn,two-dqn",
        "--preset",
        "tiny",
        "--config",
        str(_config(tmp_path, steps)),
        "--db",
        f"sqlite:///{tmp_path / 'r.db'}",
        "--jobs",
        "2",
        "-q",
    ]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_running_and_queued_jobs_within_seconds(sig, tmp_path):
    db = f"sqlite:///{tmp_path / 'r.db'}"
    proc = _popen(*_sweep(tmp_path, 50_000), SAFECLI_RESULTS=str(tmp_path / "res"))
    try:
        wait_for(lambda: _max_step(db) >= 100, 180, "the first checkpoint", poll=0.1)
        t0 = time.monotonic()
        # Ctrl-C reaches the whole process group; SIGTERM (a scheduler) only the command.
        os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        stopped_in = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            kill_group(proc)
    assert stopped_in < 15, stopped_in
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "run the same command again" in lines[0], err
    statuses = _status(db)
    assert statuses and set(statuses) == {"pending"}  # released, none left "running"
    assert len(statuses) <= 2 * 1  # the queued jobs never started (1 seed per job)


def test_a_worker_killed_by_the_os_fails_only_its_own_job(tmp_path):
    db = f"sqlite:///{tmp_path / 'r.db'}"
    args = [
        "run",
        "--env",
        "continuum",
        "--algo",
        "dqn,joint-dqn",
        "--theta",
        "0.9",
        "--preset",
        "tiny",
        "--config",
        str(_config(tmp_path, 1500)),
        "--db",
        db,
        "--jobs",
        "2",
        "-q",
    ]
    env = dict(SAFECLI_RESULTS=str(tmp_path / "res"))
    proc = _popen(*args, **env)
    try:
        wait_for(
            lambda: sum(s == "running" for s in _status(db)) == 2 and _max_step(db) >= 100,
            180,
            "both jobs running",
            poll=0.1,
        )
        victim = next(r for r in run_statuses(db) if r[0] == "dqn")
        os.kill(int(victim[3].rsplit(":", 1)[1]), signal.SIGKILL)  # as the OOM killer does
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            kill_group(proc)
    assert proc.returncode == 1, err
    assert "continuum/dqn" in err and "SIGKILL" in err and "out of memory" in err
    by_algo = {algo: status for algo, status, _, _ in run_statuses(db)}
    assert by_algo["joint-dqn"] == "finished"  # the other job went on to the end
    shown = CliRunner().invoke(app, ["status", "--json", "--db", db], env={"SAFECLI_DB": None})
    assert '"interrupted"' in shown.stdout  # the killed one is resumable (shown as such)


@pytest.mark.parametrize(
    "url,path",
    [
        ("sqlite:///rel/x.db", "rel/x.db"),
        ("sqlite:////abs/x.db", "/abs/x.db"),
        ("sqlite:///file:/tmp/a%20b.db?mode=ro&uri=true", "/tmp/a b.db"),
        ("sqlite:///file:///abs/c.db?uri=true", "/abs/c.db"),
        ("sqlite://", None),
        ("sqlite:///file::memory:?cache=shared&uri=true", None),
    ],
)
def test_the_file_a_sqlite_url_opens(url, path):
    """Checks, checkpoints and the deleted-file watch all look at the file SQLite opens,
    not at a literal ``file:…`` folder (which would be created beside the command)."""
    from sqlalchemy.engine import make_url

    from safecli.store.urls import sqlite_path

    assert sqlite_path(make_url(url)) == path
