"""The CLI's conventions: --version, completion, SAFECLI_DB, a quiet exit into a closed
pipe, --json on run / dry run / report with notes on stderr, one option set for run and
sweep-theta, --theta comma lists, --set overrides in the run identity, pydantic config
errors all at once, the published schema, terminal width, Table 1 in a terminal, VI
progress."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import typer.main
from typer.testing import CliRunner

from safecli.cli import app
from safecli.config import ConfigError, expand_runs, load_experiments
from tests.conftest import REPO, TINY_TOML

ENV = {"SAFECLI_DB": None, "COLUMNS": "200"}


def invoke(*args: str, env: dict | None = None):
    return CliRunner().invoke(app, list(args), env={**ENV, **(env or {})})


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(
        TINY_TOML.replace("[presets.tiny]", "[domains.continuum]\nlr = 1e-3\n\n[presets.tiny]")
    )
    return path


def _plan(config: Path, tmp_path: Path, *args: str) -> dict:
    res = invoke(
        "run", "--env", "continuum", "--preset", "tiny", "--config", str(config),
        "--db", f"sqlite:///{tmp_path / 'plan.db'}", "--dry-run", "--json", *args,
    )  # fmt: skip
    assert res.exit_code == 0, res.stderr
    return json.loads(res.stdout)


# ---- --version, completion, --db ---------------------------------------------------------
def test_version_prints_package_version_and_commit():
    res = invoke("--version")
    assert res.exit_code == 0
    assert res.stdout.startswith("safecli 0.1.0")
    head = subprocess.run(
        ["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO, capture_output=True, text=True
    )
    if head.returncode == 0:
        assert f"(git {head.stdout.strip()})" in res.stdout


def test_completion_is_offered_and_db_help_is_readable():
    top = invoke("--help")
    assert "--install-completion" in top.stdout and "--show-completion" in top.stdout
    run_help = invoke("run", "--help").stdout
    assert "SAFECLI_DB" in run_help and "sqlite:///results/safecli.db" in run_help
    assert "result store ." not in run_help
    assert "[default: paper]" in run_help  # defaults are shown


def test_db_comes_from_safecli_db(tmp_path):
    missing = tmp_path / "from-env.db"
    res = invoke("status", env={"SAFECLI_DB": f"sqlite:///{missing}"})
    assert res.exit_code == 2 and "from-env.db" in res.stderr and "no database" in res.stderr


@pytest.mark.parametrize("args", [["algos"], ["report", "--help"]])
def test_a_reader_that_leaves_early_ends_the_command_quietly(args):
    """``safecli algos | head -1``: once head has its line and has gone, the next write
    meets a pipe with no reader; the command stops with 128 + SIGPIPE and no message.
    The reader here has gone before the first write, so every write meets it."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        res = subprocess.run(
            [sys.executable, "-m", "safecli.cli", *args],
            cwd=REPO,
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    finally:
        os.close(write_end)
    assert (res.returncode, res.stderr) == (141, "")


# ---- one option set ---------------------------------------------------------------------
def _options(command: str) -> dict[str, str]:
    click_cmd = typer.main.get_command(app).commands[command]
    return {
        p.opts[0]: p.help or ""
        for p in click_cmd.params
        if p.param_type_name == "option" and p.opts[0] != "--help"
    }


def test_sweep_theta_has_runs_options_each_with_help():
    run, sweep = _options("run"), _options("sweep-theta")
    assert set(sweep) == set(run) - {"--env"}  # sweep-theta's domain is its argument
    assert all(sweep[o] == run[o] for o in sweep)  # the same definitions
    assert all(h.strip() for h in sweep.values()), sweep


def test_theta_takes_comma_lists(config, tmp_path):
    plan = _plan(config, tmp_path, "--algo", "two-dqn", "--theta", "0.9,0.95", "--theta", "0.97")
    assert [j["theta"] for j in plan["jobs"]] == [0.9, 0.95, 0.97]


def test_sweep_theta_dry_run_takes_seed_executor_json(config, tmp_path):
    res = invoke(
        "sweep-theta", "continuum", "--preset", "tiny", "--config", str(config),
        "--db", f"sqlite:///{tmp_path / 's.db'}", "--dry-run", "--json",
        "--seed", "3", "--executor", "local", "--algo", "dqn,two-dqn",
    )  # fmt: skip
    assert res.exit_code == 0, res.stderr
    jobs = json.loads(res.stdout)["jobs"]
    assert [(j["algo"], j["theta"]) for j in jobs] == [("dqn", None)] + [
        ("two-dqn", t) for t in (0.95, 0.96, 0.97, 0.98, 0.99)
    ]
    assert all(j["seeds"] == [3] for j in jobs)
    assert not (tmp_path / "s.db").exists()


def test_dry_run_json_counts_the_value_iteration_solve(config, tmp_path):
    folder = tmp_path / "fresh"
    folder.mkdir()
    before = _tree(tmp_path)
    plan = _plan(config, tmp_path, "--algo", "dqn,vi-dqn")
    assert [s["env"] for s in plan["vi_solves"]] == ["continuum"]
    steps = sum(j["seconds"] for j in plan["jobs"])
    fixed = plan["vi_solves"][0]["seconds"] + plan["start_seconds"]
    assert plan["seconds_one_core"] == pytest.approx(steps + fixed)
    assert plan["runs_to_run"] == 4 and _tree(tmp_path) == before  # a dry run writes nothing


# ---- --set ---------------------------------------------------------------------------------
def test_set_enters_the_identity_only_when_it_changes_a_value(config, tmp_path):
    def hashes(*sets: str) -> list[str]:
        args = [a for s in sets for a in ("--set", s)]
        return [j["config_hash"] for j in _plan(config, tmp_path, "--algo", "dqn", *args)["jobs"]]

    base = hashes()
    assert hashes("domains.continuum.lr=1e-3") == base  # the file's own value
    assert hashes("domains.continuum.lr=5e-4") != base
    assert hashes("defaults.train_steps=800") != base
    assert hashes("presets.tiny.domains.continuum.lr=5e-4") == hashes("domains.continuum.lr=5e-4")


@pytest.mark.parametrize(
    "item,needle",
    [
        ("domains.continuum.lrr=1", "[domains.continuum]: unknown key 'lrr'"),
        (
            "defaults.batch_size=big",
            "[defaults] batch_size has the wrong type: expected an integer",
        ),
        ("defaults.lr=-1", "[defaults] lr must be in (0, 1], got -1"),
        ("lr", "expected KEY=VALUE"),
    ],
)
def test_bad_set_is_one_line_exit_2(config, tmp_path, item, needle):
    res = invoke(
        "run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--config",
        str(config), "--db", f"sqlite:///{tmp_path / 'x.db'}", "--set", item,
    )  # fmt: skip
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1 and needle in lines[0], res.stderr
    assert not (tmp_path / "x.db").exists()


def test_overrides_equal_to_the_paper_file_keep_paper_db_identities(paper_toml):
    exp = load_experiments(
        paper_toml, ["domains.urban.hidden=[128, 128]", "domains.urban.train_steps=60000"]
    )
    specs = expand_runs(exp, ["urban"], ["dqn", "two-dqn", "joint-dqn"], "paper")
    assert {s.algo: s.config_hash for s in specs} == {
        "dqn": "6ba0b84351661919",
        "two-dqn": "38d46b310e9ab67f",
        "joint-dqn": "9118b650f16f2290",
    }


# ---- config validation ---------------------------------------------------------------------
def test_every_error_of_the_file_at_once_in_its_own_table(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text(
        '[defaults]\nlr = "fast"\n[domains.urban]\nbatch_size = 1.5\n'
        '[presets.a.algos.two-dqn]\nmask_rule = "x"\n'
    )
    with pytest.raises(ConfigError) as e:
        load_experiments(p)
    text = str(e.value)
    assert "\n" not in text and "3 problems" in text
    assert "[defaults] lr has the wrong type: expected a number, got 'fast'" in text
    assert "[domains.urban] batch_size has the wrong type: expected an integer" in text
    assert "[presets.a.algos.two-dqn] mask_rule must be one of absolute, relative" in text
    assert "subhunt" not in text  # not blamed on a domain it merely reaches


def test_committed_schema_is_up_to_date():
    from safecli.config import schema_spec
    from safecli.config.schema import json_schema

    committed = json.loads((REPO / "experiments.schema.json").read_text())
    fresh = json_schema(schema_spec())
    assert committed == fresh, "run: safecli config schema --out experiments.schema.json"
    assert (REPO / "experiments.toml").read_text().startswith("#:schema ./experiments.schema.json")
    out = invoke("config", "schema")
    assert out.exit_code == 0 and json.loads(out.stdout) == committed


def test_schema_rejects_what_the_loader_rejects(tmp_path):
    from safecli.config import schema_spec
    from safecli.config.schema import problems as check

    def problems(raw):
        return check(raw, schema_spec())

    good = load_experiments(REPO / "experiments.toml")
    assert good.presets and problems({"presets": {"a": {}}}) == []
    assert problems({"presets": {"a": {"defaults": {"eps_end": 2.0}}}}) == [
        "[presets.a.defaults] eps_end must be in [0, 1], got 2.0"
    ]


# ---- a tiny run, then --json and clean stdout ------------------------------------------------
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("conv")
    cfg = tmp / "experiments.toml"
    cfg.write_text(TINY_TOML.replace("train_steps = 600", "train_steps = 300"))
    db = f"sqlite:///{tmp / 'r.db'}"
    args = ["run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--config", str(cfg)]
    first = invoke(*args, "--db", db, "--json")
    again = invoke(*args, "--db", db, "--json")
    return tmp, db, first, again


def test_run_json_says_what_was_trained_and_skipped(trained):
    _, _, first, again = trained
    assert first.exit_code == 0, first.stderr
    a, b = json.loads(first.stdout), json.loads(again.stdout)
    (job,) = a["jobs"]
    assert a["trained"] == 2 and a["skipped"] == 0 and a["failed"] == 0
    assert job["trained_seeds"] == [0, 1] and len(job["config_hash"]) == 16
    assert sorted(job["run_ids"]) == ["0", "1"]  # seed → run id (JSON keys are text)
    assert b["trained"] == 0 and b["skipped"] == 2 and b["jobs"][0]["run_ids"] == job["run_ids"]


def test_report_csv_on_stdout_is_a_clean_csv_and_json_lists_files(trained):
    from safecli.report.table1 import JSON_KEYS

    tmp, db, _, _ = trained
    res = invoke("report", "table1", "--format", "csv", "--db", db, "--out", str(tmp / "rep"))
    assert res.exit_code == 0, res.stderr
    rows = list(csv.DictReader(io.StringIO(res.stdout)))
    assert rows and set(JSON_KEYS) <= set(rows[0]) and rows[0]["env"] == "continuum"
    assert "wrote" in res.stderr and "wrote" not in res.stdout
    j = invoke("report", "fig3", "--json", "--db", db, "--out", str(tmp / "rep"))
    assert j.exit_code == 0, (j.stderr, repr(j.exception))
    payload = json.loads(j.stdout)
    assert payload["report"] == "fig3" and payload["files"]
    assert all(Path(f).exists() for f in payload["files"])


def test_status_fits_the_terminal(trained):
    _, db, _, _ = trained
    res = invoke("status", "--db", db, env={"COLUMNS": "70"})
    assert res.exit_code == 0
    assert max(len(line) for line in res.stdout.splitlines()) <= 70


def test_table1_in_a_terminal_is_a_rich_table_without_the_tabular_learner(trained):
    from rich.console import Console

    from safecli.report.table1 import table1_frame, to_markdown
    from safecli.report.table1_rich import rich_tables
    from safecli.store.engine import make_engine

    _, db, _, _ = trained
    df = table1_frame(make_engine(db, create=False))
    tab = df.assign(algo="tabular-safety", env="subhunt")
    both = pd.concat([df, tab], ignore_index=True)
    console = Console(record=True, width=100)
    for item in rich_tables(both):
        console.print(item, markup=not isinstance(item, str))
    text = console.export_text()
    assert "┃" in text or "│" in text  # drawn as a table, not Markdown pipes
    assert "Continuum World" in text and "Not a competitor" in text
    md = to_markdown(both)
    assert "return: tabular P_safe" not in md and "tabular P_safe on Sub Hunt" in md


# ---- progress ------------------------------------------------------------------------------
def test_progress_bars_show_the_time_remaining():
    from rich.progress import TimeRemainingColumn

    from safecli.runner.executor import progress_columns

    assert any(isinstance(c, TimeRemainingColumn) for c in progress_columns())


def test_value_iteration_reports_progress(tmp_path):
    from safecli.groundtruth.continuum import load_or_solve_continuum
    from safecli.groundtruth.progress import reporting

    calls = []
    with reporting(lambda d, done, total: calls.append((d, done, total))):
        load_or_solve_continuum(tmp_path, grid=8, nodes=3)
    assert calls and {c[0] for c in calls} == {"continuum"}
    assert all(0 <= done < total for _, done, total in calls)
    assert os.path.exists(tmp_path / "groundtruth")
