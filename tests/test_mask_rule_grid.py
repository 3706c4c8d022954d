"""Mask rules × θ at deployment: ``safecli evaluate`` over a grid stores each point once
(an identical call again stores nothing), bad input is one line and exit 2 with nothing
stored, and ``safecli report mask-rules`` pairs every rule and θ with the paper's rule at
the baseline θ seed by seed, as a hand computation does."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from typer.testing import CliRunner

from safecli.cli import app
from safecli.report.mask_rule_grid import grid_table, markdown, own_rule
from tests.conftest import TINY_TOML

GRID = ("--mask-rule", "absolute,budget", "--theta", "0.5,0.9", "--episodes", "12")


def _invoke(*argv: str):
    return CliRunner().invoke(app, list(argv), env={"SAFECLI_DB": None, "SAFECLI_DEBUG": None})


def _evaluations(db: Path) -> list[tuple]:
    con = sqlite3.connect(db)
    rows = con.execute(
        "SELECT run_id, mask_rule, theta, episodes, eval_seed, unsafe, started_terminal,"
        " return_mean FROM evaluations ORDER BY id"
    ).fetchall()
    con.close()
    return rows


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """Two seeds of Joint-DQN (masked) and one of DQN (no mask), tiny budgets."""
    from tests.conftest import run_cli

    tmp = tmp_path_factory.mktemp("grid")
    (tmp / "experiments.toml").write_text(TINY_TOML)
    db = tmp / "g.db"
    res = run_cli(
        "run", "--env", "continuum", "--algo", "dqn,joint-dqn", "--preset", "tiny",
        "--seed", "0,1", "-q", "--db", f"sqlite:///{db}",
        "--config", str(tmp / "experiments.toml"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return db


@pytest.fixture
def db(trained, tmp_path) -> Path:
    shutil.copy(trained, tmp_path / "g.db")
    shutil.copytree(trained.with_name("g.results"), tmp_path / "g.results")
    return tmp_path / "g.db"


def _run_ids(db: Path, algo: str) -> list[int]:
    con = sqlite3.connect(db)
    ids = [i for (i,) in con.execute("SELECT id FROM runs WHERE algo = ? ORDER BY id", (algo,))]
    con.close()
    return ids


def test_a_grid_stores_each_point_once_and_a_repeat_stores_nothing(db):
    url = f"sqlite:///{db}"
    masked, unmasked = _run_ids(db, "joint-dqn"), _run_ids(db, "dqn")
    first = _invoke("evaluate", "--env", "continuum", *GRID, "--json", "--db", url)
    assert first.exit_code == 0, first.stderr
    rows = json.loads(first.stdout)
    assert len(rows) == len(masked) * 2 * 2 and not any(r["repeat"] for r in rows)
    stored = _evaluations(db)
    points = {(run, rule, theta) for run, rule, theta, *_ in stored}
    assert points == {(r, m, t) for r in masked for m in ("absolute", "budget") for t in (0.5, 0.9)}
    assert len(stored) == len(points) and {e[3:5] for e in stored} == {(12, 0)}
    # the runs without a mask: named in one line, not evaluated
    (skipped,) = [line for line in first.stderr.splitlines() if "not evaluated" in line]
    assert skipped.endswith(
        f"not evaluated: runs {', '.join(map(str, unmasked))} (dqn uses no safety mask)"
    )
    assert len([line for line in first.stderr.splitlines() if "] run " in line]) == len(rows)

    again = _invoke("evaluate", "--env", "continuum", *GRID, "--json", "--db", url)
    assert again.exit_code == 0, again.stderr
    assert _evaluations(db) == stored
    repeated = json.loads(again.stdout)
    assert all(r["repeat"] for r in repeated)
    assert [r["evaluation_id"] for r in repeated] == [r["evaluation_id"] for r in rows]
    assert "0 stored, 8 reused" in again.stderr
    # the same points named by run id, or one alone: the stored rows again
    by_id = _invoke("evaluate", *map(str, masked), *GRID, "--db", url)
    assert by_id.exit_code == 0 and "0 stored, 8 reused" in by_id.stderr, by_id.stderr
    one = ("evaluate", str(masked[0]), "--mask-rule", "budget", "--theta", "0.5",
           "--episodes", "12", "--db", url)  # fmt: skip
    as_json = _invoke(*one, "--json")
    assert as_json.exit_code == 0 and json.loads(as_json.stdout)["repeat"] is True  # a dict
    assert "a repeat of evaluation" in _invoke(*one).stderr
    assert _evaluations(db) == stored


BAD = {
    "θ out of range": (["J0", "J1", "--theta", "0.5,1.5"], "--theta: θ must be in [0, 1]"),
    "unknown rule": (["J0", "--mask-rule", "absolute,sometimes"], "--mask-rule 'sometimes'"),
    "ids and a selection": (["J0", "--env", "continuum"], "not both"),
    "nothing to evaluate": ([], "give one or more RUN_IDs"),
    "unknown domain": (["--env", "nowhere"], "unknown domain 'nowhere'"),
    "unknown algorithm": (["--algo", "nope"], "unknown algorithm 'nope'"),
    "a backwards seed range": (["--env", "continuum", "--seed", "3-1"], "runs backwards"),
    "a missing run among ids": (["J0", "999", "--theta", "0.5"], "no run 999"),
    "an unmasked run among ids": (["J0", "D0", "--theta", "0.5"], "uses no safety mask"),
    "a selection matching nothing": (["--env", "continuum", "--preset", "paper"], "no finished"),
    "a selection without a mask": (["--algo", "dqn", "--theta", "0.5"], "no selected run"),
    "no best checkpoint": (["J0", "--deploy", "best", "--theta", "0.5,0.9"], "no best policy"),
    "too many episodes": (["J0", "J1", "--episodes", str(10**12)], "--episodes"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_grid_input_is_one_line_and_stores_nothing(case, db):
    argv, says = BAD[case]
    ids = {"J0": _run_ids(db, "joint-dqn")[0], "J1": _run_ids(db, "joint-dqn")[1]}
    ids["D0"] = _run_ids(db, "dqn")[0]
    argv = [str(ids.get(a, a)) for a in argv]
    before = sorted(p.name for p in db.parent.rglob("*") if not p.name.endswith(("-wal", "-shm")))
    res = _invoke("evaluate", *argv, "--db", f"sqlite:///{db}")
    assert res.exit_code == 2, (case, res.stderr, res.exception)
    (line,) = res.stderr.strip().splitlines()
    assert says in line, line
    assert _evaluations(db) == []
    after = sorted(p.name for p in db.parent.rglob("*") if not p.name.endswith(("-wal", "-shm")))
    assert after == before


def test_the_report_pairs_the_stored_grid_with_the_baseline(db):
    url = f"sqlite:///{db}"
    none_yet = _invoke("report", "mask-rules", "--env", "continuum", "--db", url)
    assert none_yet.exit_code == 2 and "safecli evaluate --env continuum" in none_yet.stderr
    assert _invoke("evaluate", "--env", "continuum", *GRID, "--db", url).exit_code == 0
    res = _invoke("report", "mask-rules", "--env", "continuum", "--baseline-theta", "0.9",
                  "--json", "--db", url)  # fmt: skip
    assert res.exit_code == 0, res.stderr
    report = json.loads(res.stdout)
    assert (report["episodes"], report["eval_seed"]) == (12, 0)
    rows = {(r["rule"], r["theta"]): r for r in report["rows"]}
    assert set(rows) == {(m, t) for m in ("absolute", "budget") for t in (0.5, 0.9)}
    assert rows[("absolute", 0.9)]["baseline"] and rows[("absolute", 0.9)]["d_unsafe_pp"] is None
    # by hand from the stored rows: unsafe % per seed, the budget at 0.5 minus the baseline
    ev = pd.DataFrame(
        _evaluations(db),
        columns=["run", "rule", "theta", "episodes", "eval_seed", "unsafe", "st", "ret"],
    )
    ev["pct"] = 100 * ev["unsafe"] / (ev["episodes"] - ev["st"])
    pick = ev.set_index(["rule", "theta", "run"]).sort_index()
    d = pick.loc[("budget", 0.5), "pct"] - pick.loc[("absolute", 0.9), "pct"]
    row = rows[("budget", 0.5)]
    assert row["d_unsafe_pp"] == pytest.approx(d.mean())
    assert row["seeds_safer"] == int((d < 0).sum()) and row["seeds_paired"] == 2
    assert row["d_unsafe_pp_ci"] is None  # two seeds: no interval
    one_seed = _invoke("report", "mask-rules", "--env", "continuum", "--baseline-theta", "0.9",
                       "--seed", "1", "--json", "--db", url)  # fmt: skip
    assert {tuple(r["seeds"]) for r in json.loads(one_seed.stdout)["rows"]} == {(1,)}
    text = _invoke("report", "mask-rules", "--env", "continuum", "--db", url).stdout
    assert "| baseline |" not in text  # at the default baseline θ 0.99 nothing was evaluated
    assert "No Δ without the absolute rule (the paper's) at θ = 0.99" in text
    # evaluations of another size beside them: pairing needs one size, the report says so
    smaller = ("evaluate", str(_run_ids(db, "joint-dqn")[0]), "--episodes", "8", "--db", url)
    assert _invoke(*smaller).exit_code == 0
    two = _invoke("report", "mask-rules", "--env", "continuum", "--db", url)
    assert (
        two.exit_code == 2 and "(8 episodes on stream 0, 12 episodes on stream 0)" in two.stderr
    ), two.stderr
    picked = ("report", "mask-rules", "--env", "continuum", "--episodes", "12", "--db", url)
    assert _invoke(*picked).stdout == text


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["mask-rules"], "needs --env"),
        (["mask-rules", "--env", "continuum", "--deploy", "rule"], "--deploy is last or best"),
        (["mask-rules", "--env", "continuum", "--baseline-theta", "2"], "θ must be in [0, 1]"),
        (["mask-rules", "--env", "continuum", "--format", "csv"], "do not apply"),
        (["table1", "--baseline-theta", "0.9"], "for 'report mask-rules' only"),
    ],
)
def test_bad_report_input_is_one_line(argv, says, db):
    res = _invoke("report", *argv, "--db", f"sqlite:///{db}")
    assert res.exit_code == 2, res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert says in line, line


def _synthetic() -> pd.DataFrame:
    """One cell, seeds 0-3: the baseline (absolute at 0.99) lacks seed 3, the budget rule
    lacks seed 0; a second cell has no baseline at all."""
    rows = []
    values = {
        ("absolute", 0.99): {0: (2.0, 1.0), 1: (1.0, 1.2), 2: (3.0, 0.8)},
        ("absolute", 0.999): {0: (1.5, 0.9), 1: (1.0, 1.3), 2: (2.0, 0.7), 3: (0.5, 1.0)},
        ("budget", 0.999): {1: (0.5, 1.0), 2: (1.0, 0.9), 3: (0.0, 1.3)},
    }
    for (rule, theta), seeds in values.items():
        for seed, (unsafe, ret) in seeds.items():
            rows.append(("paper", "two-dqn", 0.99, rule, theta, seed, unsafe, ret, 0.1))
    rows.append(("paper", "joint-dqn", 0.99, "relative", 0.99, 0, 1.0, 1.0, 0.0))
    columns = ["preset", "algo", "trained_theta", "rule", "theta", "seed"]
    return pd.DataFrame(rows, columns=[*columns, "unsafe_pct", "return_mean", "fallback_rate"])


def _t_interval(d: np.ndarray) -> list[float]:
    half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    return [d.mean() - half, d.mean() + half]


def test_the_paired_differences_are_a_hand_computation():
    rows = {(r["algo"], r["rule"], r["theta"]): r for r in grid_table(_synthetic(), 0.99)}
    base = rows[("two-dqn", "absolute", 0.99)]
    assert base["baseline"] and base["seeds"] == [0, 1, 2] and base["d_unsafe_pp"] is None
    assert base["unsafe_pct"] == pytest.approx(2.0)
    lo, hi = _t_interval(np.array([2.0, 1.0, 3.0]))
    assert lo < 0 and base["unsafe_pct_ci"] == pytest.approx([0.0, hi])  # a rate: clipped

    other = rows[("two-dqn", "absolute", 0.999)]  # seeds 0, 1, 2 paired (3 has no baseline)
    d_u = np.array([1.5, 1.0, 2.0]) - np.array([2.0, 1.0, 3.0])
    d_r = np.array([0.9, 1.3, 0.7]) - np.array([1.0, 1.2, 0.8])
    assert other["seeds"] == [0, 1, 2, 3] and other["seeds_paired"] == 3
    assert other["d_unsafe_pp"] == pytest.approx(d_u.mean())
    assert other["d_unsafe_pp_ci"] == pytest.approx(_t_interval(d_u))
    assert other["seeds_safer"] == 2  # seed 1 ties
    assert other["d_return"] == pytest.approx(d_r.mean())
    assert other["d_return_ci"] == pytest.approx(_t_interval(d_r))
    assert other["p_safer"] == pytest.approx(stats.ttest_1samp(d_u, 0.0, alternative="less")[1])

    budget = rows[("two-dqn", "budget", 0.999)]  # seeds 1, 2 paired: no interval
    assert budget["seeds_paired"] == 2 and budget["seeds_safer"] == 2
    assert budget["d_unsafe_pp"] == pytest.approx(np.mean([0.5 - 1.0, 1.0 - 3.0]))
    assert budget["d_unsafe_pp_ci"] is None and budget["return_ci"] == pytest.approx(
        _t_interval(np.array([1.0, 0.9, 1.3]))  # its own three seeds: an interval
    )

    lone = rows[("joint-dqn", "relative", 0.99)]  # its cell has no baseline
    assert lone["seeds_paired"] is None and not lone["baseline"]
    text = markdown(list(rows.values()), "urban", {"episodes": 10, "eval_seed": 0}, 0.99)
    assert "| paper | two-dqn | 0.99 | absolute | 0.999 | 4 |" in text
    assert "| baseline | — | baseline |" in text and "| 2/3 |" in text
    assert "Each [a, b] is a 95 % Student-t interval" in text
    assert "No Δ without the absolute rule (the paper's) at θ = 0.99" in text


def test_a_rule_left_unset_is_the_runs_own():
    assert own_rule(json.dumps({"algo_settings": {"mask_rule": "relative"}})) == "relative"
    assert own_rule(json.dumps({"algo_settings": {}})) == "absolute"


def test_the_runs_own_rule_named_or_left_out_is_one_evaluation(db):
    url = f"sqlite:///{db}"
    run = str(_run_ids(db, "joint-dqn")[0])
    first = _invoke("evaluate", run, "--episodes", "12", "--json", "--db", url)
    assert first.exit_code == 0, first.stderr
    named = _invoke("evaluate", run, "--episodes", "12", "--mask-rule", "absolute", "--json",
                    "--db", url)  # fmt: skip
    assert named.exit_code == 0 and json.loads(named.stdout)["repeat"] is True, named.stderr
    assert len(_evaluations(db)) == 1
