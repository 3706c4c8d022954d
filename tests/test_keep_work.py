"""Kept work through the CLI: reports never spoil tracked files, failed runs never hide
finished ones, finished runs can be re-evaluated, watched, retried and removed, and a
dry run or a quick preset is what it says."""

from __future__ import annotations

import json
import re
import shutil
import sqlite3
import subprocess
from pathlib import Path

import pytest

from safecli.config import expand_runs, load_experiments
from safecli.store import runs as store
from safecli.store.engine import make_engine
from tests.conftest import REPO, TINY_TOML
from tests.conftest import run_cli as run_subprocess


class _Result:
    def __init__(self, r):
        self.returncode, self.stdout, self.stderr = r.exit_code, r.stdout, r.stderr


def run_cli(*args: str, env: dict | None = None) -> _Result:
    """The CLI in this process (a subprocess costs seconds of imports per call); the
    fixture's training run and one report call go through the real entry point."""
    import os

    from typer.testing import CliRunner

    from safecli.cli import app

    old = os.getcwd()
    os.chdir((env or {}).get("CWD", str(REPO)))
    try:
        return _Result(CliRunner().invoke(app, list(args), env={"SAFECLI_DB": None}))
    finally:
        os.chdir(old)


def _rows(db: Path, sql: str) -> list[tuple]:
    con = sqlite3.connect(db)
    try:
        return con.execute(sql).fetchall()
    finally:
        con.close()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One finished tiny DQN run on Continuum World (seed 0)."""
    tmp = tmp_path_factory.mktemp("keep")
    config = tmp / "experiments.toml"
    config.write_text(TINY_TOML)
    db = tmp / "k.db"
    res = run_subprocess(
        "run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--seed", "0", "-q",
        "--db", f"sqlite:///{db}", "--config", str(config),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return db, config


def _copy(trained, tmp_path: Path) -> tuple[Path, str, Path]:
    db, config = trained
    dst = tmp_path / "k.db"
    shutil.copy(db, dst)
    shutil.copytree(db.with_name("k.results"), tmp_path / "k.results")
    return dst, f"sqlite:///{dst}", config


# ---- report output ------------------------------------------------------------------------
def _git_repo(root: Path) -> None:
    subprocess.run(["git", "init", "-q", str(root)], check=True)
    cmd = ["git", "-C", str(root), "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run([*cmd, "add", "-A"], check=True)
    subprocess.run([*cmd, "commit", "-qm", "reference"], check=True)


def test_report_default_is_beside_the_db_and_never_overwrites_tracked_files(tmp_path):
    repo = tmp_path / "repo"
    (repo / "reports").mkdir(parents=True)
    (repo / "reports" / "table1.md").write_text("the reference\n")
    make_engine(f"sqlite:///{repo}/results/safecli.db").dispose()
    ref = repo / "results" / "safecli.results" / "reports"
    ref.mkdir(parents=True)
    (ref / "table1.md").write_text("tracked too\n")
    (repo / ".gitignore").write_text("*.db*\n")
    _git_repo(repo)

    # The default output folder holds a tracked table1.md: refused, nothing written.
    res = run_subprocess("report", "table1", env={"CWD": str(repo)})
    assert res.returncode == 2 and "tracked by git" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert (ref / "table1.md").read_text() == "tracked too\n"
    # Named explicitly, the folder may be overwritten; stderr lists every file written.
    res = run_cli("report", "table1", "--format", "md", "--format", "csv", "--out", "reports",
                  env={"CWD": str(repo)})  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "no finished runs" in (repo / "reports" / "table1.md").read_text()
    wrote = [line for line in res.stderr.splitlines() if line.startswith("safecli: wrote ")]
    assert {Path(w.split()[-1]).name for w in wrote} == {"table1.md", "table1.csv"}
    assert not list(repo.glob("reports/.reports.tmp-*"))

    # An untracked default folder is written without --out.
    other = tmp_path / "plain"
    other.mkdir()
    res = run_cli("report", "table1", "--db", f"sqlite:///{repo}/results/safecli.db",
                  env={"CWD": str(other)})  # fmt: skip
    assert res.returncode == 2  # still the tracked folder beside that database
    make_engine(f"sqlite:///{other}/x.db").dispose()
    res = run_cli("report", "table1", "--db", f"sqlite:///{other}/x.db", env={"CWD": str(other)})
    assert res.returncode == 0, res.stderr
    assert (other / "x.results" / "reports" / "table1.md").exists()
    assert f"wrote {other}/x.results/reports/table1.md" in res.stderr


def test_interrupted_report_leaves_the_old_files_whole(tmp_path, monkeypatch):
    from safecli.report import output

    out = tmp_path / "out"
    out.mkdir()
    (out / "table1.md").write_text("old\n")
    (out / "index.html").write_text("old index\n")

    def half_done(name, engine, folder, formats, *_):
        (Path(folder) / "table1.md").write_text("new but half")
        raise KeyboardInterrupt

    monkeypatch.setattr(output, "render", half_done)
    with pytest.raises(KeyboardInterrupt):
        output.write_report("all", None, out, None, explicit=True)
    assert (out / "table1.md").read_text() == "old\n"
    assert (out / "index.html").read_text() == "old index\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary left


# ---- failed runs, runs list / retry / rm -----------------------------------------------------
def _failed_newer_config(url: str, config: Path) -> int:
    """A run of the same cell under a newer configuration that failed at run time."""
    text = config.read_text().replace("train_steps = 600", "train_steps = 400")
    newer = config.with_name("newer.toml")
    newer.write_text(text)
    spec = expand_runs(load_experiments(newer), ["continuum"], ["dqn"], "tiny")[0]
    engine = make_engine(url)
    ids = store.register_runs(
        engine, config_hash=spec.config_hash, seeds=[0], env="continuum", algo="dqn",
        theta=None, preset="tiny", config_json=json.dumps(spec.identity(), sort_keys=True),
        total_steps=spec.total_steps, provenance={},
    )  # fmt: skip
    store.fail_runs(engine, [ids[0]], "RuntimeError: boom")
    engine.dispose()
    return ids[0]


def test_failed_run_never_hides_finished_one_then_retry_and_rm(trained, tmp_path):
    db, url, config = _copy(trained, tmp_path)
    failed = _failed_newer_config(url, config)
    table = run_cli("report", "table1", "--db", url)
    assert table.returncode == 0, table.stderr
    row = next(line for line in table.stdout.splitlines() if line.startswith("| Continuum World"))
    assert "—" not in row and "partial" not in row  # the finished run's numbers
    assert f"runs {failed}" in table.stdout  # the failed one is listed apart

    listed = run_cli("runs", "list", "--status", "failed", "--json", "--db", url)
    assert [r["run_id"] for r in json.loads(listed.stdout)] == [failed]
    assert "boom" in json.loads(listed.stdout)[0]["error"]

    # Retry: the failed run trains with the settings it was made with, and now shows.
    res = run_cli("runs", "retry", str(failed), "-q", "--db", url)
    assert res.returncode == 0, res.stderr
    assert _rows(db, f"SELECT status, step FROM runs WHERE id = {failed}") == [("finished", 400)]
    assert (tmp_path / "k.results" / "policies" / f"run-{failed}.pt").exists()
    table = run_cli("report", "table1", "--format", "json", "--db", url)
    cell = json.loads(table.stdout)[0]
    assert cell["seeds"] == 1 and not cell["partial"]

    # rm: asks unless --yes (here: no terminal, so it refuses); removes rows and files.
    res = run_cli("runs", "rm", str(failed), "--db", url)
    assert res.returncode == 2 and "--yes" in res.stderr
    assert _rows(db, f"SELECT count(*) FROM runs WHERE id = {failed}") == [(1,)]
    kept = tmp_path / "k.results" / "policies" / f"run-{failed}.pt"
    best = kept.with_name(f"run-{failed}-best.pt")  # as a deploy_best run keeps it
    best.write_bytes(kept.read_bytes())
    res = run_cli("runs", "rm", str(failed), "--yes", "--db", url)
    assert res.returncode == 0, res.stderr
    assert not best.exists()
    for table_name in ("runs", "metrics", "run_arrays", "evaluations"):
        col = "id" if table_name == "runs" else "run_id"
        assert _rows(db, f"SELECT count(*) FROM {table_name} WHERE {col} = {failed}") == [(0,)]
    assert not (tmp_path / "k.results" / "policies" / f"run-{failed}.pt").exists()
    res = run_cli("runs", "rm", "12345", "--yes", "--db", url)
    assert res.returncode == 2 and "no run(s) 12345" in res.stderr


# ---- evaluate / watch -------------------------------------------------------------------------
def test_evaluate_adds_rows_and_keeps_the_final_numbers(trained, tmp_path):
    db, url, _ = _copy(trained, tmp_path)
    (run_id,) = _rows(db, "SELECT id FROM runs")[0]
    final = _rows(db, "SELECT * FROM metrics WHERE phase = 'final'")
    res = run_cli("evaluate", str(run_id), "--episodes", "30", "--json", "--db", url)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["episodes"] == 30 and out["goal"] + out["unsafe"] + out["timeout"] <= 30
    res2 = run_cli("evaluate", str(run_id), "--episodes", "30", "--eval-seed", "1", "--db", url)
    assert res2.returncode == 0 and "30 episodes" in res2.stdout
    assert _rows(db, "SELECT count(*), sum(episodes) FROM evaluations") == [(2, 60)]
    assert _rows(db, "SELECT * FROM metrics WHERE phase = 'final'") == final
    for args, needle in [
        (["--theta", "0.5"], "uses no safety mask"),
        (["--episodes", "0"], "--episodes"),
        (["--theta", "1.5"], "θ must be in [0, 1]"),
        (["--mask-rule", "nope"], "--mask-rule 'nope': expected one of absolute"),
        (["--mask-rule", "budget"], "uses no safety mask"),
        (["--deploy", "best"], "kept no best policy"),
        (["--deploy", "rule"], "--deploy"),
    ]:
        bad = run_cli("evaluate", str(run_id), *args, "--db", url)
        assert bad.returncode == 2 and needle in bad.stderr, bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1
    missing = run_cli("evaluate", "999", "--db", url)
    assert missing.returncode == 2 and "no run 999" in missing.stderr


def test_watch_writes_a_gif(trained, tmp_path):
    from PIL import Image

    db, url, _ = _copy(trained, tmp_path)
    (run_id,) = _rows(db, "SELECT id FROM runs")[0]
    gif = tmp_path / "w.gif"
    res = run_cli("watch", str(run_id), "--episodes", "2", "--frames", "3", "--gif", str(gif),
                  "--db", url)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert len(re.findall(r"^episode \d: (goal|unsafe|timeout|started_terminal)", res.stdout,
                          re.M)) == 2  # fmt: skip
    assert Image.open(gif).n_frames >= 2
    bad = run_cli("watch", str(run_id), "--gif", str(tmp_path / "w.png"), "--db", url)
    assert bad.returncode == 2


# ---- dry run, quick preset, results folder ----------------------------------------------------
def test_quick_dry_run_plans_small_runs_and_writes_nothing(tmp_path):
    db = tmp_path / "q.db"  # a new database's folder must exist (see --db)
    res = run_cli(
        "run", "--env", "all", "--algo", "all", "--preset", "quick", "--dry-run",
        "--db", f"sqlite:///{db}", "--config", str(REPO / "experiments.toml"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    cells = re.findall(r"^(\S+) .*: (\d+) to run, (\d+) env steps", res.stdout, re.M)
    envs = {c[0].split("/")[0] for c in cells}
    assert {"subhunt", "continuum", "navigation", "urban"} <= envs
    for label, todo, steps in cells:
        assert int(steps) / int(todo) <= 10_000, label
    assert list(tmp_path.iterdir()) == []  # no database, no results folder
