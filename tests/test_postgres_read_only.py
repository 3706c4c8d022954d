"""A PostgreSQL database this user may not write: one line, exit 1, nothing changed —
whether the server is read-only or the role may only read."""

# ruff: noqa: F811  (the fixtures imported from pg_fixtures are used as arguments)

from __future__ import annotations

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from safecli.store import runs as store
from safecli.store.engine import make_engine
from tests.pg_fixtures import invoke, pg_server, pg_url  # noqa: F401  (fixtures)

pytestmark = pytest.mark.postgres


def _one_run(url: str) -> None:
    engine = make_engine(url)
    store.register_runs(
        engine, config_hash="h" * 16, seeds=(0,), env="continuum", algo="dqn", theta=None,
        preset="tiny", config_json="{}", total_steps=100, provenance={"host": "test"},
    )  # fmt: skip
    engine.dispose()


def _admin(url: str, *statements: str) -> None:
    engine = create_engine(url, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        for s in statements:
            conn.execute(text(s))
    engine.dispose()


def _refused(url: str, *args: str) -> str:
    res = invoke(*args, "--db", url)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1, res.stderr
    assert len(lines) == 1 and ("read-only" in lines[0] or "may not write" in lines[0]), lines
    assert "[SQL" not in res.stderr and "Traceback" not in res.stderr
    return lines[0]


def _count_runs(url: str) -> int:
    engine = create_engine(url)
    with engine.connect() as conn:
        n = conn.execute(text("SELECT count(*) FROM runs")).scalar()
    engine.dispose()
    return int(n)


def test_a_read_only_database_is_refused_before_anything_changes(pg_url):
    _one_run(pg_url)
    name = make_url(pg_url).database
    _admin(pg_url, f'ALTER DATABASE "{name}" SET default_transaction_read_only = on')
    _refused(pg_url, "runs", "rm", "1", "--yes")
    up = invoke("db", "upgrade", "--db", pg_url)  # at the newest revision: nothing to write
    assert up.returncode == 0 and "the newest" in up.stdout, up.stderr
    _admin(
        pg_url,
        "SET default_transaction_read_only = off",  # this connection may write again ...
        f'ALTER DATABASE "{name}" SET default_transaction_read_only = off',  # ... and all
    )
    assert _count_runs(pg_url) == 1


def test_a_role_that_may_only_read_is_refused_with_one_line(pg_url):
    _one_run(pg_url)
    role = "reader_" + make_url(pg_url).database[-8:]
    _admin(
        pg_url,
        f"CREATE ROLE {role} LOGIN PASSWORD 'readerpw'",
        f"GRANT SELECT ON ALL TABLES IN SCHEMA public TO {role}",
        f"GRANT USAGE ON SCHEMA public TO {role}",
    )
    reader = make_url(pg_url).set(username=role, password="readerpw")
    url = reader.render_as_string(hide_password=False)
    line = _refused(url, "runs", "rm", "1", "--yes")
    assert "readerpw" not in line
    listed = invoke("runs", "list", "--db", url)  # reading still works
    assert listed.returncode == 0, listed.stderr
    assert _count_runs(pg_url) == 1
