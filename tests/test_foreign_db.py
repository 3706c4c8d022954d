"""Another application's database is never touched: every command refuses it with one
line and exit code 2 before writing anything (`db upgrade` included), and none tells the
user to upgrade it."""

from __future__ import annotations

import hashlib
import sqlite3
from pathlib import Path

import pytest
from typer.testing import CliRunner

from safecli.cli import app

FOREIGN = {
    "schema_info of another app at version 1": [
        "CREATE TABLE schema_info(key TEXT PRIMARY KEY, value TEXT)",
        "INSERT INTO schema_info VALUES ('schema_version', '1')",
    ],
    "schema_info of another app at version 7": [
        "CREATE TABLE schema_info(key TEXT PRIMARY KEY, value TEXT)",
        "INSERT INTO schema_info VALUES ('schema_version', '7')",
    ],
    "schema_info with other columns": [
        "CREATE TABLE schema_info(version INTEGER)",
        "INSERT INTO schema_info VALUES (3)",
    ],
    "an alembic_version alone": [
        "CREATE TABLE alembic_version(version_num VARCHAR(32) PRIMARY KEY)",
        "INSERT INTO alembic_version VALUES ('0005')",
    ],
    "tables of its own": ["CREATE TABLE users(id INTEGER PRIMARY KEY, name TEXT)"],
}

COMMANDS = {
    "db upgrade": ["db", "upgrade"],
    "run": ["run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--seeds", "1"],
    "run --dry-run": ["run", "--env", "continuum", "--algo", "dqn", "--dry-run"],
    "status": ["status"],
    "runs list": ["runs", "list"],
    "runs rm": ["runs", "rm", "1", "--yes"],
    "evaluate": ["evaluate", "1"],
    "export": ["export", "--out", "EXPORT"],
    "report": ["report", "table1", "--out", "REPORT"],
}


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("kind", list(FOREIGN))
def test_every_command_refuses_a_foreign_database_before_writing(kind, tmp_path, tiny_config):
    db = tmp_path / "other.db"
    con = sqlite3.connect(db)
    for statement in FOREIGN[kind]:
        con.execute(statement)
    con.commit()
    con.close()
    before = _digest(tmp_path)
    for name, argv in COMMANDS.items():
        argv = [a.replace("EXPORT", str(tmp_path / "x")).replace("REPORT", str(tmp_path / "r"))
                for a in argv]  # fmt: skip
        if name.startswith("run"):
            argv += ["--config", str(tiny_config)]
        res = CliRunner().invoke(app, [*argv, "--db", f"sqlite:///{db}"], env={"SAFECLI_DB": None})
        assert res.exit_code == 2, (kind, name, res.stdout, res.stderr, res.exception)
        (line,) = res.stderr.strip().splitlines()
        assert "upgrade" not in line and "[SQL" not in line, (kind, name, line)
        assert _digest(tmp_path) == before, (kind, name)
