"""What a user sees when something is wrong: bad input is one line and exit 2 with
nothing created; a fault is one line and exit 1 (the traceback only with --debug); no SQL
or Python error text either way."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from safecli.cli import app
from tests.conftest import TINY_TOML


def _invoke(*argv: str):
    return CliRunner().invoke(app, list(argv), env={"SAFECLI_DB": None, "SAFECLI_DEBUG": None})


def _tree(folder: Path) -> list[str]:
    """Every path under ``folder``, but SQLite's -wal/-shm (made by any reader)."""
    paths = (p for p in folder.rglob("*") if not p.name.endswith(("-wal", "-shm")))
    return sorted(str(p.relative_to(folder)) for p in paths)


@pytest.fixture(scope="module")
def dqn_only(tmp_path_factory) -> Path:
    """A database holding one finished DQN run (and nothing to compare it with)."""
    from tests.conftest import run_cli

    tmp = tmp_path_factory.mktemp("dqn")
    (tmp / "experiments.toml").write_text(TINY_TOML)
    db = tmp / "d.db"
    res = run_cli(
        "run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--seed", "0", "-q",
        "--db", f"sqlite:///{db}", "--config", str(tmp / "experiments.toml"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return db


@pytest.fixture
def db(dqn_only, tmp_path) -> Path:
    shutil.copy(dqn_only, tmp_path / "d.db")
    shutil.copytree(dqn_only.with_name("d.results"), tmp_path / "d.results")
    return tmp_path / "d.db"


# ---- bad output paths: exit 2, one line saying what to do, nothing created ---------------
LONG = "n" * 300
BAD_PATHS = {
    "export --out under /proc": (["export", "--out", "/proc/safecli-x"], "not writable"),
    "export --out too long": (["export", "--out", f"OUT/{LONG}"], "shorter name"),
    "export --out a file": (["export", "--out", "OUT/afile"], "not a folder"),
    "export --out a missing parent": (["export", "--out", "OUT/no/such"], "create it first"),
    "report --out under /proc": (["report", "table1", "--out", "/proc/x"], "not writable"),
    "report --out a missing parent": (["report", "table1", "--out", "OUT/a/b"], "create it"),
    "watch --gif a folder": (["watch", "1", "--gif", "OUT/dir.gif"], "is a folder"),
    "watch --gif under /proc": (["watch", "1", "--gif", "/proc/x.gif"], "not writable"),
    "watch --gif too long": (["watch", "1", "--gif", f"OUT/{LONG}.gif"], "shorter name"),
    "config schema --out a folder": (["config", "schema", "--out", "OUT/dir.gif"], "is a folder"),
    "config schema --out /proc": (["config", "schema", "--out", "/proc/s.json"], "not writable"),
}


@pytest.mark.parametrize("case", list(BAD_PATHS))
def test_a_bad_output_path_is_one_line_and_creates_nothing(case, db, tmp_path):
    argv, says = BAD_PATHS[case]
    (tmp_path / "afile").write_text("x")
    (tmp_path / "dir.gif").mkdir()
    before = _tree(tmp_path)
    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    if argv[0] != "config":
        argv += ["--db", f"sqlite:///{db}"]
    res = _invoke(*argv)
    assert res.exit_code == 2, (case, res.stderr, res.exception)
    (line,) = res.stderr.strip().splitlines()
    assert says in line and "Errno" not in line, line
    assert _tree(tmp_path) == before


# ---- mistyped database paths and missing packages create nothing -------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "1"],
        ["runs", "rm", "1", "--yes"],
        ["runs", "retry", "1"],
        ["db", "upgrade"],
        ["watch", "1"],
        ["status"],
        ["export", "--out", "OUT/x"],
    ],  # fmt: skip
)
def test_a_mistyped_database_path_creates_no_database(argv, tmp_path):
    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    res = _invoke(*argv, "--db", f"sqlite:///{tmp_path / 'typo.db'}")
    assert res.exit_code == 2 and "no database at" in res.stderr, res.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_database_in_a_missing_folder_is_refused_before_training(tmp_path, tiny_config):
    url = f"sqlite:///{tmp_path}/nope/x.db"
    res = _invoke("run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny",
                  "--config", str(tiny_config), "--db", url)  # fmt: skip
    assert res.exit_code == 2 and "does not exist; create it first" in res.stderr, res.stderr
    assert not (tmp_path / "nope").exists()


def test_the_ray_executor_without_ray_creates_nothing(tmp_path, tiny_config):
    import importlib.util

    if importlib.util.find_spec("ray") is not None:
        pytest.skip("ray is installed here")
    res = _invoke("run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny",
                  "--executor", "ray", "--config", str(tiny_config),
                  "--db", f"sqlite:///{tmp_path / 'r.db'}")  # fmt: skip
    assert res.exit_code == 2 and "pip install 'safecli[ray]'" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["experiments.toml"]


# ---- faults: one line, exit 1, --debug for the traceback ---------------------------------
def test_an_internal_error_is_exit_1_with_one_line_and_debug_shows_it(db, monkeypatch):
    import safecli.store.queries as queries

    def broken(*args, **kwargs):
        raise TypeError("unsupported operand\nsecond line")

    monkeypatch.setattr(queries, "runs_frame", broken)
    res = _invoke("status", "--db", f"sqlite:///{db}")
    assert res.exit_code == 1
    (line,) = res.stderr.strip().splitlines()
    assert "internal error (TypeError: unsupported operand)" in line and "--debug" in line
    debug = _invoke("--debug", "status", "--db", f"sqlite:///{db}")
    assert isinstance(debug.exception, TypeError)


def test_a_read_only_database_is_one_line_and_nothing_changes(db, tmp_path, tiny_config):
    url = f"sqlite:///file:{db}?mode=ro&uri=true"  # read-only even for root
    train = ["run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--seed", "5",
             "-q", "--config", str(tiny_config)]  # fmt: skip
    for argv in (["runs", "rm", "1", "--yes"], ["evaluate", "1", "--episodes", "2"], train):
        before = _tree(tmp_path)
        res = _invoke(*argv, "--db", url)
        assert res.exit_code == 1, (argv, res.stderr)
        assert "is read-only: nothing was changed" in res.stderr.strip().splitlines()[-1]
        assert "[SQL" not in res.stderr and _tree(tmp_path) == before


def test_db_upgrade_of_a_read_only_database_writes_no_backup(tmp_path):
    from tests.conftest import REPO

    old = tmp_path / "old.db"
    # at the first revision: it needs upgrading
    shutil.copy(REPO / "reports" / "design" / "paper.db", old)
    res = _invoke("db", "upgrade", "--db", f"sqlite:///file:{old}?mode=ro&uri=true")
    assert res.exit_code == 1 and "read-only" in res.stderr, res.stderr
    assert _tree(tmp_path) == ["old.db"]


# ---- a partial database: the report renders what it can and says what is missing --------
@pytest.mark.parametrize("name", ["claims", "all"])
def test_a_report_on_a_database_of_dqn_runs_only_renders(name, db, tmp_path):
    res = _invoke("report", name, "--db", f"sqlite:///{db}", "--out", str(tmp_path / "r"))
    assert res.exit_code == 0, (res.stderr, res.exception)
    claims = (tmp_path / "r" / "claims.md").read_text()
    assert "Nothing to compare yet" in claims and "No runs to decide it" in claims


# ---- a repeated evaluation reuses its row ------------------------------------------------
def test_a_repeated_identical_evaluate_stores_one_row(db):
    args = ("evaluate", "1", "--episodes", "3", "--db", f"sqlite:///{db}")
    first, again = _invoke(*args), _invoke(*args)
    assert first.exit_code == 0 and again.exit_code == 0, again.stderr
    assert first.stdout == again.stdout and "a repeat of evaluation 1" in again.stderr
    fresh = _invoke(*args, "--eval-seed", "1")
    assert "stored as evaluation 2" in fresh.stderr
    count = sqlite3.connect(db).execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
    assert count == 2


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    name=st.text(
        st.characters(codec="utf-8", exclude_characters="/\0"), min_size=1, max_size=300
    ).filter(lambda n: n not in (".", ".."))  # pathlib folds these into the parent
)
def test_an_output_folder_name_is_checked_before_anything_is_made(name, tmp_path):
    from safecli.validation import BadInput, writable_dir

    target = tmp_path / name / "sub"
    if len(name.encode()) > 255:
        with pytest.raises(BadInput):
            writable_dir(target, "--out", create_parents=False)
    else:
        with pytest.raises(BadInput, match="create it first"):
            writable_dir(target, "--out", create_parents=False)
        assert writable_dir(tmp_path / name, "--out", create_parents=False) == tmp_path / name
    assert list(tmp_path.iterdir()) == []
