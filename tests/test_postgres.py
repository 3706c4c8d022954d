"""PostgreSQL as the store, against a real server: schema, upserts, claims, staleness,
schema revisions, and the password kept out of everything the user or the store sees."""

# ruff: noqa: F811  (the fixtures imported from pg_fixtures are used as arguments)

from __future__ import annotations

import json
import socket
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import create_engine, func, select, text, update

from safecli.store import migrations
from safecli.store import runs as store
from safecli.store.engine import StoreError, make_engine
from safecli.store.schema import Metric, Run, RunArray, SchemaInfo
from tests.pg_fixtures import (  # noqa: F401  (fixtures)
    PG_PASSWORD,
    invoke,
    metric_key_counts,
    pg_server,
    pg_url,
    run_statuses,
    write_config,
)

pytestmark = pytest.mark.postgres


def _register(engine, seeds=(0, 1), config_hash="h" * 16, env="continuum"):
    return store.register_runs(
        engine,
        config_hash=config_hash,
        seeds=seeds,
        env=env,
        algo="dqn",
        theta=None,
        preset="tiny",
        config_json="{}",
        total_steps=100,
        provenance={"host": "test"},
    )


def _metric(run_id: int, step: int, goal: int) -> dict:
    return dict(
        run_id=run_id,
        step=step,
        phase="train",
        stage=1,
        episodes=10,
        goal=goal,
        unsafe=1,
        timeout=0,
        started_terminal=0,
        return_mean=0.5,
        wall_seconds=1.0,
    )


def test_schema_creation_is_idempotent_across_concurrent_processes(pg_url):
    code = "import sys; from safecli.store.engine import make_engine; make_engine(sys.argv[1])"
    procs = [
        subprocess.Popen([sys.executable, "-c", code, pg_url], stderr=subprocess.PIPE, text=True)
        for _ in range(6)
    ]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 6, errors
    engine = make_engine(pg_url)  # and once more, on the existing schema
    with engine.connect() as conn:
        assert conn.execute(select(func.count()).select_from(SchemaInfo)).scalar() == 1
        tables = conn.execute(
            text("SELECT count(*) FROM information_schema.tables WHERE table_schema = 'public'")
        ).scalar()
        revisions = conn.execute(text("SELECT version_num FROM alembic_version")).scalars().all()
    # runs, metrics, run_arrays, evaluations, schema_info, and Alembic's alembic_version
    assert tables == 6
    assert revisions == [migrations.head()]  # stamped once, at the newest revision
    engine.dispose()


def test_upserts_on_natural_keys_never_duplicate(pg_url):
    engine = make_engine(pg_url)
    ids = _register(engine)
    assert _register(engine) == ids  # registering again finds the same runs
    store.upsert_metrics(engine, [_metric(ids[0], 100, goal=3), _metric(ids[1], 100, goal=4)])
    store.upsert_metrics(engine, [_metric(ids[0], 100, goal=7)])  # a retried write
    store.put_array(engine, ids[0], "grid", np.zeros((2, 2), np.float32))
    store.put_array(engine, ids[0], "grid", np.ones((2, 2), np.float32))
    with engine.connect() as conn:
        assert conn.execute(select(func.count()).select_from(Run)).scalar() == 2
        goals = dict(conn.execute(select(Metric.run_id, Metric.goal)).all())
        assert conn.execute(select(func.count()).select_from(RunArray)).scalar() == 1
    assert goals == {ids[0]: 7, ids[1]: 4}
    np.testing.assert_array_equal(store.get_array(engine, ids[0], "grid"), np.ones((2, 2)))
    engine.dispose()


def test_claim_skips_a_run_another_transaction_has_locked(pg_url):
    engine = make_engine(pg_url)
    ids = _register(engine)
    other = create_engine(pg_url)
    with other.connect() as conn, conn.begin():
        # Another worker is in the middle of claiming run 0.
        conn.execute(select(Run.id).where(Run.id == ids[0]).with_for_update())
        got = store.claim_runs(engine, [ids[0], ids[1]], owner="me:1")
    assert got == [ids[1]]
    assert store.claim_runs(engine, [ids[0], ids[1]], owner="you:2") == [ids[0]]
    other.dispose()
    engine.dispose()


def test_bound_parameters_store_hostile_text_verbatim(pg_url):
    engine = make_engine(pg_url)
    hostile = "x'); DROP TABLE runs; --"
    ids = _register(engine, seeds=(0,), env=hostile, config_hash="q'\"; --")
    with engine.connect() as conn:
        assert conn.execute(select(Run.env).where(Run.id == ids[0])).scalar() == hostile
    assert store.finished_seeds(engine, "q'\"; --") == set()
    engine.dispose()


@pytest.mark.parametrize(
    "found,needle",
    [("9999", "is newer than this safecli's"), ("0002", "run `safecli db upgrade")],
)
def test_database_of_another_schema_revision_is_refused(pg_url, found, needle):
    engine = make_engine(pg_url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = :v"), {"v": found})
    engine.dispose()
    with pytest.raises(StoreError, match=needle.replace("`", ".")):
        make_engine(pg_url)
    res = invoke("run", "--env", "continuum", "--algo", "dqn", "--db", pg_url)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]
    assert PG_PASSWORD not in res.stderr and "Traceback" not in res.stderr


def test_password_never_shown_in_output_reports_or_provenance(pg_url, tmp_path):
    cfg = write_config(tmp_path)
    env = dict(SAFECLI_RESULTS=str(tmp_path / "results"), COLUMNS="200")
    args = ["--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--config", str(cfg)]
    outputs = [
        invoke("run", *args, "--dry-run", "--db", pg_url, **env),
        invoke("run", *args, "--db", pg_url, **env),  # with the progress display
        invoke("status", "--db", pg_url, **env),
        invoke("status", "--json", "--db", pg_url, **env),
        invoke(
            "report",
            "table1",
            "--format",
            "md",
            "--format",
            "json",
            "--out",
            str(tmp_path / "rep"),
            "--db",
            pg_url,
            **env,
        ),
        invoke("status", **{**env, "SAFECLI_DB": pg_url}),
    ]
    assert all(r.returncode == 0 for r in outputs), [r.stderr for r in outputs]
    seen = "".join(r.stdout + r.stderr for r in outputs)
    assert "postgres:***@127.0.0.1" in seen  # the URL is shown, masked
    assert PG_PASSWORD not in seen
    for f in (tmp_path / "rep").rglob("*"):
        if f.is_file():
            assert PG_PASSWORD.encode() not in f.read_bytes(), f
    engine = create_engine(pg_url)
    with engine.connect() as conn:
        # Every text column of every stored run, provenance included.
        dump = " ".join(str(v) for row in conn.execute(select(Run)).all() for v in row)
        metrics = " ".join(str(v) for row in conn.execute(select(Metric)).all() for v in row)
    engine.dispose()
    assert "continuum" in dump and PG_PASSWORD not in dump and PG_PASSWORD not in metrics


def _run_tiny_dqn(pg_url: str, tmp_path: Path, quiet: bool = True):
    cfg = write_config(tmp_path)
    return invoke(
        "run",
        "--env",
        "continuum",
        "--algo",
        "dqn",
        "--preset",
        "tiny",
        "--config",
        str(cfg),
        "--db",
        pg_url,
        *(["-q"] if quiet else []),
        SAFECLI_RESULTS=str(tmp_path / "results"),
    )


def _set_run(pg_url: str, seed: int, heartbeat_age: timedelta, owner: str) -> None:
    engine = create_engine(pg_url)
    with engine.begin() as conn:
        run_id = conn.execute(select(Run.id).where(Run.seed == seed)).scalar_one()
        conn.execute(
            update(Run)
            .where(Run.id == run_id)
            .values(
                status="running", owner=owner, heartbeat=store.utcnow() - heartbeat_age, step=100
            )
        )
        conn.execute(
            Metric.__table__.delete().where(Metric.run_id == run_id, Metric.phase == "final")
        )
    engine.dispose()


def test_stale_run_is_shown_interrupted_and_resumed_but_a_live_one_is_left(pg_url, tmp_path):
    assert _run_tiny_dqn(pg_url, tmp_path).returncode == 0
    # seed 0's worker on another machine is alive; seed 1's went silent ten minutes ago
    _set_run(pg_url, seed=0, heartbeat_age=timedelta(seconds=1), owner="elsewhere:4242")
    _set_run(pg_url, seed=1, heartbeat_age=timedelta(minutes=10), owner="elsewhere:4243")
    shown = invoke("status", "--json", "--db", pg_url)
    assert [r["status"] for r in json.loads(shown.stdout)["runs"]] == ["running", "interrupted"]
    again = _run_tiny_dqn(pg_url, tmp_path, quiet=False)
    assert again.returncode == 0, again.stderr
    assert "trained 1 run(s), skipped 1" in again.stderr
    (_, s0, _, o0), (_, s1, _, o1) = run_statuses(pg_url)
    assert (s0, o0) == ("running", "elsewhere:4242")
    assert s1 == "finished" and o1.startswith(f"{socket.gethostname()}:")
    finals = [k for k, n in metric_key_counts(pg_url).items() if k[1] == "final" and n == 1]
    assert len(finals) == 1  # the resumed run's final evaluation, once
