"""`--algo all` is the paper's experiment; `benchmark` and `every` name the rest; a bare
`run` never starts the whole study."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from safecli.algorithms import ALGO_GROUPS, ALGORITHMS, algorithms_in_group
from safecli.cli import app
from tests.conftest import TINY_TOML

ENV = {"SAFECLI_DB": None, "COLUMNS": "200"}


def invoke(*args: str):
    return CliRunner().invoke(app, list(args), env=ENV)


def _planned(tmp_path: Path, env: str, algo: str) -> list[str]:
    config = tmp_path / "experiments.toml"
    config.write_text(TINY_TOML)
    res = invoke(
        "run", "--env", env, "--algo", algo, "--preset", "tiny", "--config", str(config),
        "--db", f"sqlite:///{tmp_path / 'plan.db'}", "--dry-run", "--json",
    )  # fmt: skip
    assert res.exit_code == 0, res.stderr
    return sorted({j["algo"] for j in json.loads(res.stdout)["jobs"]})


def test_all_is_the_papers_four_algorithms(tmp_path):
    assert _planned(tmp_path, "subhunt", "all") == ["dqn", "joint-dqn", "two-dqn", "vi-dqn"]


def test_all_leaves_out_vi_dqn_where_the_domain_has_no_model(tmp_path):
    assert _planned(tmp_path, "navigation", "all") == ["dqn", "joint-dqn", "two-dqn"]


def test_benchmark_adds_the_baselines(tmp_path):
    extra = {"penalty-dqn", "lagrangian-dqn", "deploy-shield"}
    paper = set(algorithms_in_group("all"))
    assert set(_planned(tmp_path, "subhunt", "benchmark")) == paper | extra


def test_every_is_every_algorithm(tmp_path):
    assert set(_planned(tmp_path, "subhunt", "every")) == set(ALGORITHMS)


def test_every_algorithm_is_in_some_group():
    assert set(algorithms_in_group("every")) == set(ALGORITHMS)
    assert all(algorithms_in_group(g) for g in ALGO_GROUPS)


@pytest.mark.parametrize("argv", [["run"], ["run", "--dry-run"], ["run", "--algo", "dqn"]])
def test_run_without_env_exits_2_naming_env_all(argv, tmp_path):
    res = invoke(*argv, "--db", f"sqlite:///{tmp_path / 'r.db'}")
    assert res.exit_code == 2
    assert "--env all" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_algos_lists_the_groups():
    res = invoke("algos")
    assert res.exit_code == 0
    assert "all        dqn,two-dqn,joint-dqn,vi-dqn" in res.stdout
    assert "penalty-dqn     benchmark" in res.stdout
