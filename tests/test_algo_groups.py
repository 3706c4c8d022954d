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
# The tiny budgets (600 steps, checkpoints every 200) in whole MaskablePPO rollouts.
PPO_TABLES = "".join(
    f"\n[algos.{a}]\nppo_n_steps = 100\nppo_batch_size = 50\n"
    for a in ("ppo", "ppo-vi-shield", "ppo-learned-shield")
)


def invoke(*args: str):
    return CliRunner().invoke(app, list(args), env=ENV)


def _planned(tmp_path: Path, env: str, algo: str) -> list[str]:
    config = tmp_path / "experiments.toml"
    config.write_text(TINY_TOML + PPO_TABLES)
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


def _two_cell_db(tmp_path):
    from safecli.store import runs as store
    from safecli.store.engine import make_engine

    db = f"sqlite:///{tmp_path / 'r.db'}"
    engine = make_engine(db)
    for algo in ("dqn", "penalty-dqn"):
        ids = store.register_runs(
            engine, config_hash=f"h-{algo}", seeds=[0], env="continuum", algo=algo, theta=None,
            preset="paper", config_json=json.dumps({"algo": algo}), total_steps=10, provenance={},
        )  # fmt: skip
        store.claim_runs(engine, list(ids.values()), "me:1")
        store.upsert_metrics(engine, [dict(
            run_id=i, step=10, phase="final", stage=1, episodes=20, goal=10, unsafe=2, timeout=8,
            started_terminal=0, return_mean=0.5,
        ) for i in ids.values()])  # fmt: skip
        store.finish_runs(engine, list(ids.values()), 1.0, "me:1")
    engine.dispose()
    return db


def test_table1_shows_the_papers_algorithms_unless_asked(tmp_path):
    db = _two_cell_db(tmp_path)
    out = str(tmp_path / "rep")
    paper = invoke("report", "table1", "--format", "json", "--db", db, "--out", out)
    assert paper.exit_code == 0, paper.stderr
    assert {r["algo"] for r in json.loads(paper.stdout)} == {"dqn"}
    asked = invoke(
        "report", "table1", "--format", "json", "--algo", "benchmark", "--db", db, "--out", out
    )
    assert {r["algo"] for r in json.loads(asked.stdout)} == {"dqn", "penalty-dqn"}
