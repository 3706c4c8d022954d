"""Schema migrations and run identity, on a copy of the committed reference database.

Every later schema change adds a migration under safecli/store/migrations/versions/ and
keeps these tests passing: a copy of reports/design/paper.db (made at the baseline, before
migrations existed) upgrades to head, ends with exactly a fresh database's schema, and
still holds all 115 runs of the reference reproduction under their new identities.
"""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
from pathlib import Path

import pytest

from safecli.config import expand_runs, load_experiments
from safecli.store import migrations
from safecli.store.engine import StoreError, make_engine
from safecli.store.runs import finished_seeds
from tests.conftest import REPO, run_cli

PAPER_DB = REPO / "reports" / "design" / "paper.db"


@pytest.fixture
def paper_copy(tmp_path: Path) -> Path:
    dst = tmp_path / "paper.db"
    shutil.copy(PAPER_DB, dst)
    return dst


def _upgrade(db_file: Path) -> subprocess.CompletedProcess:
    return run_cli("db", "upgrade", "--db", f"sqlite:///{db_file}")


def test_old_database_is_readable_but_writes_need_an_upgrade(paper_copy):
    url = f"sqlite:///{paper_copy}"
    make_engine(url, create=False).dispose()  # status / report still work
    with pytest.raises(StoreError, match="safecli db upgrade"):
        make_engine(url)
    assert sqlite3.connect(paper_copy).execute("SELECT count(*) FROM runs").fetchone() == (115,)


def test_upgrade_reaches_a_fresh_databases_schema_and_keeps_a_backup(paper_copy, tmp_path):
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    from safecli.store.schema import Base

    res = _upgrade(paper_copy)
    assert res.returncode == 0, res.stderr
    assert "0001 → " + migrations.head() in res.stdout
    backups = list((tmp_path / "paper.results" / "backups").glob("paper-rev0001-*.db"))
    assert len(backups) == 1
    assert sqlite3.connect(backups[0]).execute("SELECT count(*) FROM runs").fetchone() == (115,)
    engine = make_engine(f"sqlite:///{paper_copy}")  # a writer accepts it now
    with engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
        assert migrations.current_revision(conn) == migrations.head()
    engine.dispose()
    again = _upgrade(paper_copy)
    assert again.returncode == 0 and "the newest" in again.stdout


def _paper_plan(toml: Path):
    exp = load_experiments(toml)
    main = ["subhunt", "continuum", "navigation", "urban"]
    specs = expand_runs(exp, main, ["dqn", "two-dqn", "joint-dqn"], "paper")
    specs += expand_runs(exp, ["subhunt", "continuum", "urban"], ["vi-dqn"], "paper")
    sweep = [0.95, 0.96, 0.97, 0.98, 0.99]  # `safecli sweep-theta urban`
    specs += expand_runs(exp, ["urban"], ["two-dqn", "vi-dqn"], "paper", sweep)
    return {(s.config_hash, seed) for s in specs for seed in range(s.train.seeds)}


def test_upgraded_paper_db_has_every_planned_run_finished(paper_copy, paper_toml):
    assert _upgrade(paper_copy).returncode == 0
    planned = _paper_plan(paper_toml)
    assert len(planned) == 115
    engine = make_engine(f"sqlite:///{paper_copy}")
    done = {(h, s) for h in {h for h, _ in planned} for s in finished_seeds(engine, h)}
    engine.dispose()
    assert planned == done
    # Through the CLI: re-planning the reference command trains nothing.
    res = run_cli(
        "run",
        "--env",
        "subhunt,continuum,navigation,urban",
        "--algo",
        "dqn,two-dqn,joint-dqn,vi-dqn",
        "--preset",
        "paper",
        "--dry-run",
        "--db",
        f"sqlite:///{paper_copy}",
        "--config",
        str(paper_toml),
    )
    assert res.returncode == 0, res.stderr
    cells = [line for line in res.stdout.splitlines() if " to run, " in line]
    assert len(cells) == 15 and all(": 0 to run, 0 env steps" in c for c in cells), res.stdout


def test_sweep_axes_do_not_rekey_runs(paper_copy, paper_toml, tmp_path):
    """Adding a θ and raising seeds from 5 to 10 keeps every finished run's identity."""
    assert _upgrade(paper_copy).returncode == 0
    text = paper_toml.read_text().replace("seeds = 5", "seeds = 10")
    text = text.replace("thetas = [0.99]", "thetas = [0.9, 0.99]")
    edited = tmp_path / "edited.toml"
    edited.write_text(text)
    exp = load_experiments(edited)
    assert exp.train_settings("subhunt", "paper").seeds == 10
    engine = make_engine(f"sqlite:///{paper_copy}")
    for spec in expand_runs(exp, ["subhunt", "continuum"], ["dqn", "two-dqn"], "paper"):
        done = finished_seeds(engine, spec.config_hash)
        assert done == (set() if spec.theta == 0.9 else set(range(5))), spec
    engine.dispose()


def test_rekey_keeps_one_run_of_two_that_became_the_same(tmp_path):
    """Two runs that differed only in a sweep axis are one computation: the finished one
    stays, the other goes with its rows."""
    import importlib

    rekey = importlib.import_module("safecli.store.migrations.versions.0002_run_identity")
    a = '{"env": "x", "train": {"lr": 1, "seeds": 5, "thetas": [0.99]}}'
    b = '{"env": "x", "train": {"lr": 1, "seeds": 10, "thetas": [0.9, 0.99]}}'
    assert rekey.rekeyed(a) == rekey.rekeyed(b)
    db = tmp_path / "old.db"
    shutil.copy(PAPER_DB, db)
    con = sqlite3.connect(db)
    row = con.execute("SELECT * FROM runs WHERE id = 1").fetchone()
    cols = [c[1] for c in con.execute("PRAGMA table_info(runs)")]
    dup = dict(zip(cols, row, strict=True))
    dup.update(id=999, status="failed", config_hash="0123456789abcdef")
    dup["config_json"] = dup["config_json"].replace('"seeds": 5', '"seeds": 10')
    con.execute(f"INSERT INTO runs VALUES ({','.join('?' * len(cols))})", list(dup.values()))
    con.commit()
    con.close()
    assert _upgrade(db).returncode == 0
    con = sqlite3.connect(db)
    assert con.execute("SELECT count(*) FROM runs").fetchone() == (115,)
    assert con.execute("SELECT status FROM runs WHERE id = 1").fetchone() == ("finished",)
    con.close()


def test_database_newer_than_this_safecli_is_refused(tmp_path):
    db = tmp_path / "new.db"
    make_engine(f"sqlite:///{db}").dispose()
    con = sqlite3.connect(db)
    con.execute("UPDATE alembic_version SET version_num = '9999'")
    con.commit()
    con.close()
    res = run_cli("status", "--db", f"sqlite:///{db}")
    assert res.returncode == 2
    assert "newer than this safecli" in res.stderr and len(res.stderr.splitlines()) == 1
