"""Shared helpers and fixtures for the scale-out tests: a real PostgreSQL, the real CLI.

Import the fixtures into a test module (``from tests.pg_fixtures import pg_server, ...``)
or by name. A PostgreSQL server comes from ``$SAFECLI_TEST_PG_URL`` when that is set (the
one `scripts/ci_services.sh` starts), else a throwaway one is started with
`scripts/pg_test_server.sh`; without psycopg or the server binaries the tests skip.
Tests that stop and start the server (faults) always use a throwaway server of their own.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PG_SCRIPT = REPO / "scripts" / "pg_test_server.sh"
PG_PASSWORD = "secretpw"

# A sweep small enough for a test, on the one domain every checkout has: 2 jobs (DQN and
# Two-DQN at θ = 0.9), 2 seeds each, checkpoints every 100 steps.
TINY_TOML = """
[defaults]
train_steps = 300
checkpoint_every = 100
learning_starts = 50
buffer_size = 1000
target_update = 100
eval_episodes = 5
final_episodes = 50
seeds = 2
thetas = [0.9]

[presets.tiny]

[presets.long.defaults]
train_steps = {long_steps}
"""
SWEEP = ["--env", "continuum", "--algo", "dqn,two-dqn"]


def write_config(directory: Path, long_steps: int = 3000) -> Path:
    """The tiny experiments.toml in ``directory``; preset ``long`` trains ``long_steps``."""
    path = directory / "experiments.toml"
    path.write_text(TINY_TOML.format(long_steps=long_steps))
    return path


def cli_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "SAFECLI_DB"}
    env.update(RAY_USAGE_STATS_ENABLED="0", SAFECLI_RAY_NUM_CPUS="2", PYTHONUNBUFFERED="1")
    env.update(extra)
    return env


def cli_args(*args: str) -> list[str]:
    return [sys.executable, "-m", "safecli.cli", *args]


def invoke(*args: str, timeout: float = 240, cwd: Path | None = None, **env: str):
    """Run ``safecli ARGS`` in a fresh process; return the CompletedProcess (text)."""
    return subprocess.run(
        cli_args(*args),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or REPO,
        env=cli_env(**env),
    )


def cli_popen(*args: str, cwd: Path | None = None, **env: str) -> subprocess.Popen:
    return subprocess.Popen(
        cli_args(*args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd or REPO,
        env=cli_env(**env),
        start_new_session=True,  # its own process group, so a kill reaches only it
    )


def table1(db_url: str, out: Path) -> list[dict]:
    """Table 1 of the store as JSON rows (through the real CLI)."""
    res = invoke("report", "table1", "--format", "json", "--out", str(out), "--db", db_url)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def sqlalchemy_engine(url: str):
    from sqlalchemy import create_engine

    return create_engine(url)


def metric_key_counts(url: str) -> dict[tuple[int, str, int], int]:
    """How many metrics rows each ``(run, phase, step)`` has."""
    from sqlalchemy import func, select

    from safecli.store.schema import Metric

    engine = sqlalchemy_engine(url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(
                select(Metric.run_id, Metric.phase, Metric.step, func.count()).group_by(
                    Metric.run_id, Metric.phase, Metric.step
                )
            ).all()
    finally:
        engine.dispose()
    return {(r, p, s): n for r, p, s, n in rows}


def run_statuses(url: str) -> list[tuple[str, str, int, str]]:
    """``(algo, status, seed, owner)`` of every run, as stored (not as shown)."""
    from sqlalchemy import select

    from safecli.store.schema import Run

    engine = sqlalchemy_engine(url)
    try:
        with engine.connect() as conn:
            return [
                tuple(r)
                for r in conn.execute(
                    select(Run.algo, Run.status, Run.seed, Run.owner).order_by(Run.id)
                ).all()
            ]
    finally:
        engine.dispose()


def expected_metric_keys(steps: int, every: int, final_step: int) -> set[tuple[str, int]]:
    """``(phase, step)`` points one run of a single-stage algorithm must have."""
    keys = {(p, s) for s in range(every, steps + 1, every) for p in ("rollout", "train")}
    return keys | {("final", final_step)}


def max_metric_step(url: str) -> int:
    """The furthest metrics step recorded so far (0 when none, or no table yet)."""
    if url.startswith("sqlite:///"):
        path = url.removeprefix("sqlite:///")
        if not Path(path).exists():
            return 0
        try:
            con = sqlite3.connect(path, timeout=5)
            try:
                return con.execute("SELECT coalesce(max(step), 0) FROM metrics").fetchone()[0]
            finally:
                con.close()
        except sqlite3.Error:
            return 0
    from sqlalchemy import text

    engine = sqlalchemy_engine(url)
    try:
        with engine.connect() as conn:
            return conn.execute(text("SELECT coalesce(max(step), 0) FROM metrics")).scalar()
    except Exception:
        return 0
    finally:
        engine.dispose()


def wait_for(predicate: Callable[[], bool], timeout: float, what: str, poll: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL a process started by `cli_popen` and everything it started."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


# ---- PostgreSQL -----------------------------------------------------------------------------
def pg_binaries_available() -> bool:
    return (
        PG_SCRIPT.exists()
        and subprocess.run(["bash", str(PG_SCRIPT), "available"], capture_output=True).returncode
        == 0
    )


def _need_psycopg() -> None:
    pytest.importorskip("psycopg", reason="psycopg is not installed (pip install -e '.[postgres]')")


@dataclass
class PgServer:
    """A throwaway server started by `scripts/pg_test_server.sh` (or an external one)."""

    url: str  # of its default test database
    directory: str | None  # None: an external server this code does not control

    def _script(self, action: str) -> None:
        assert self.directory, "an external server cannot be stopped or started"
        subprocess.run(
            ["bash", str(PG_SCRIPT), action, self.directory],
            check=True,
            capture_output=True,
            env={**os.environ, "PGTEST_NO_INSTALL": "1"},
        )

    def stop(self) -> None:
        self._script("stop")

    def kill(self) -> None:
        self._script("kill")

    def start(self) -> None:
        self._script("start")

    def destroy(self) -> None:
        if self.directory:
            self._script("destroy")

    def admin_url(self) -> str:
        from sqlalchemy.engine import make_url

        return make_url(self.url).set(database="postgres").render_as_string(hide_password=False)

    def new_database(self) -> str:
        """A fresh, empty database on this server; return its URL."""
        from sqlalchemy import create_engine
        from sqlalchemy.engine import make_url

        name = f"t_{uuid.uuid4().hex[:12]}"  # generated here: safe to place in DDL
        engine = create_engine(self.admin_url(), isolation_level="AUTOCOMMIT")
        try:
            with engine.connect() as conn:
                conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
        finally:
            engine.dispose()
        return make_url(self.url).set(database=name).render_as_string(hide_password=False)


def start_throwaway_pg() -> PgServer:
    res = subprocess.run(
        ["bash", str(PG_SCRIPT), "start"],
        capture_output=True,
        text=True,
        env={**os.environ, "PGTEST_NO_INSTALL": "1", "PGTEST_PASSWORD": PG_PASSWORD},
        timeout=120,
    )
    if res.returncode != 0:
        pytest.fail(f"could not start a PostgreSQL test server:\n{res.stderr}")
    values = dict(line.split("=", 1) for line in res.stdout.split() if "=" in line)
    return PgServer(values["SAFECLI_TEST_PG_URL"], values["PGTEST_DIR"])


@pytest.fixture(scope="module")
def pg_server() -> Iterator[PgServer]:
    """The shared server: ``$SAFECLI_TEST_PG_URL``, else a throwaway one for this module."""
    _need_psycopg()
    external = os.environ.get("SAFECLI_TEST_PG_URL")
    if external:
        yield PgServer(external, None)
        return
    if not pg_binaries_available():
        pytest.skip("no PostgreSQL server binaries (scripts/pg_test_server.sh available)")
    server = start_throwaway_pg()
    try:
        yield server
    finally:
        server.destroy()


@pytest.fixture()
def own_pg_server() -> Iterator[PgServer]:
    """A throwaway server this test may stop, kill and start again."""
    _need_psycopg()
    if not pg_binaries_available():
        pytest.skip("no PostgreSQL server binaries (scripts/pg_test_server.sh available)")
    server = start_throwaway_pg()
    try:
        yield server
    finally:
        server.destroy()


@pytest.fixture()
def pg_url(pg_server: PgServer) -> str:
    """The URL of a fresh, empty database for this test."""
    return pg_server.new_database()


# ---- a reference sweep, computed once per test session --------------------------------------
_REFERENCE: dict[str, list[dict]] = {}


def reference_table(
    tmp_root: Path, preset: str = "tiny", sweep: list[str] | None = None, long_steps: int = 3000
) -> list[dict]:
    """Table 1 of a sweep through the local executor on SQLite, uninterrupted (cached per
    session: the numbers must come from the same code as the run they are compared with)."""
    sweep = sweep or SWEEP
    key = f"{preset}:{long_steps}:{' '.join(sweep)}"
    if key not in _REFERENCE:
        work = tmp_root / f"reference-{len(_REFERENCE)}"
        work.mkdir(parents=True)
        cfg = write_config(work, long_steps=long_steps)
        db = f"sqlite:///{work / 'ref.db'}"
        res = invoke("run", *sweep, "--preset", preset, "--config", str(cfg), "--db", db, "-q")
        assert res.returncode == 0, res.stderr
        _REFERENCE[key] = table1(db, work / "report")
    return _REFERENCE[key]
