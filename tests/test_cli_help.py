"""Help pages read cleanly (no <bool> beside flags, no RST markup, examples), choices are
listed, and shell completion offers domain, algorithm and report names."""

from __future__ import annotations

import inspect
import json
import os
import subprocess
import sys

import pytest
import typer.main
from typer.testing import CliRunner

from safecli.cli import app
from tests.conftest import REPO

ENV = {"SAFECLI_DB": None, "COLUMNS": "120"}


def invoke(*args: str):
    return CliRunner().invoke(app, list(args), env=ENV)


def _commands() -> list[list[str]]:
    out = []
    for name, cmd in typer.main.get_command(app).commands.items():
        subs = getattr(cmd, "commands", None)
        out += [[name, sub] for sub in subs] if subs else [[name]]
    return out


@pytest.mark.parametrize("command", _commands(), ids=" ".join)
def test_help_has_no_flag_types_and_no_rst_markup(command):
    res = invoke(*command, "--help")
    assert res.exit_code == 0, res.output
    assert "<bool>" not in res.stdout
    assert "``" not in res.stdout and "`" not in res.stdout


@pytest.mark.parametrize("command", _commands(), ids=" ".join)
def test_each_summary_is_one_line(command):
    """The command list of a help page shows a command's first paragraph as it stands, its
    line breaks included: it must be a single line."""
    group = typer.main.get_command(app)
    for name in command:
        group = group.commands[name]
    summary = inspect.cleandoc(group.help or "").split("\n\n")[0]
    assert summary and "\n" not in summary, summary


@pytest.mark.parametrize("command", ["run", "report", "evaluate", "watch", "export", "sweep"])
def test_main_help_pages_show_examples(command):
    text = invoke(command, "--help").stdout
    assert "Example" in text and f"safecli {command} " in text


def test_executor_and_style_are_listed_choices():
    assert "<local|ray>" in invoke("run", "--help").stdout
    assert "<screen|paper>" in invoke("report", "--help").stdout
    bad = invoke("run", "--env", "continuum", "--executor", "slurm")
    assert bad.exit_code == 2 and "slurm" in bad.stderr


def test_figure_style_choices_are_the_plotting_styles():
    from safecli.cli.options import FigureStyle
    from safecli.report.plotting import STYLES

    assert [s.value for s in FigureStyle] == list(STYLES)


def test_watch_eval_seed_has_help():
    text = invoke("watch", "--help").stdout
    assert "--eval-seed" in text and "fresh episodes" in text


def _complete(words: str) -> list[str]:
    env = {
        **os.environ,
        "_SAFECLI_COMPLETE": "complete_bash",
        "COMP_WORDS": words,
        "COMP_CWORD": str(len(words.split(" ")) - 1),
        "PYTHONPATH": str(REPO),
    }
    code = "import sys; from safecli.cli import main; sys.argv[0] = 'safecli'; main()"
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    return res.stdout.split()


@pytest.mark.parametrize(
    ("words", "expected"),
    [
        ("safecli run --env con", ["continuum"]),
        ("safecli run --algo dqn,jo", ["dqn,joint-dqn"]),
        ("safecli run --algo bench", ["benchmark"]),
        ("safecli report cla", ["claims"]),
        ("safecli sweep-theta ur", ["urban"]),
    ],
)
def test_completion_offers_names(words, expected):
    assert _complete(words) == expected


def test_theta_for_an_unmasked_algorithm_gets_a_note(tmp_path):
    res = invoke(
        "run", "--env", "continuum", "--algo", "dqn,two-dqn", "--theta", "0.9", "--preset",
        "quick", "--db", f"sqlite:///{tmp_path / 'p.db'}", "--dry-run", "--json",
    )  # fmt: skip
    assert res.exit_code == 0, res.stderr
    assert "--theta applies to masked algorithms only; dqn run without one" in res.stderr
    json.loads(res.stdout)


def test_status_fits_80_columns_with_whole_headers(tmp_path):
    from safecli.store import runs as store
    from safecli.store.engine import make_engine

    db = f"sqlite:///{tmp_path / 's.db'}"
    engine = make_engine(db)
    for env, algo, theta in (("navigation", "lagrangian-dqn", None), ("urban", "two-dqn", 0.99)):
        store.register_runs(
            engine, config_hash=f"{env}-{algo}", seeds=[0, 1], env=env, algo=algo, theta=theta,
            preset="paper", config_json="{}", total_steps=100, provenance={},
        )  # fmt: skip
    engine.dispose()
    res = CliRunner().invoke(app, ["status", "--db", db], env={**ENV, "COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80 and "…" not in res.stdout
    header = next(line for line in lines if line.startswith("env"))
    assert header.split() == ["env", "algo", "θ", "preset", "done", "run", "intr", "fail", "todo",
                              "steps"]  # fmt: skip
    assert "lagrangian-dqn" in res.stdout
