"""`report goals`: the learned-mask goals from per-seed values, on all and held-out seeds."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from safecli.report import goals

DESIGN_SEEDS = (0, 1, 2, 3, 4)  # what every run of these tables records it was chosen on


def _row(preset, env, algo, unsafe, returns):
    return {
        "preset": preset,
        "env": env,
        "algo": algo,
        "seeds": len(unsafe),
        "seed_unsafe_pct": dict(enumerate(unsafe)),
        "seed_returns": dict(enumerate(returns)),
        "run_ids": [hash((preset, env, algo, s)) for s in range(len(unsafe))],
    }


def _patch(monkeypatch, rows, learning, best_rows=(), rule_rows=None, best_rule_rows=()):
    ids = [
        i for r in (*rows, *best_rows, *(rule_rows or ()), *best_rule_rows) for i in r["run_ids"]
    ]
    monkeypatch.setattr(goals, "design_seeds_of", lambda engine: dict.fromkeys(ids, DESIGN_SEEDS))
    frames = {
        "last": pd.DataFrame(rows),
        "best": pd.DataFrame(list(best_rows)),
        "rule": pd.DataFrame(rows if rule_rows is None else rule_rows),
        "best-rule": pd.DataFrame(list(best_rule_rows)),
    }
    monkeypatch.setattr(goals, "table1_frame", lambda engine, deploy="last": frames[deploy])
    monkeypatch.setattr(goals, "learning_unsafe_rates", lambda engine, preset: learning)


def test_urban_goal_met_by_one_alternative_and_judged_on_held_out_seeds(monkeypatch):
    rng = np.random.default_rng(0)
    n = 10
    dqn = _row("strong", "urban", "dqn", 3 + rng.normal(0, 0.2, n), 0.45 + rng.normal(0, 0.01, n))
    two = _row(
        "strong", "urban", "two-dqn", 0.5 + rng.normal(0, 0.1, n), 0.44 + rng.normal(0, 0.01, n)
    )
    joint = _row("strong", "urban", "joint-dqn", 3.2 + rng.normal(0, 0.1, n), np.full(n, 0.45))
    learning = {
        ("urban", "dqn"): {s: 6.0 + 0.1 * s for s in range(n)},
        ("urban", "two-dqn"): {s: 4.0 + 0.1 * s for s in range(n)},
        ("urban", "joint-dqn"): {s: 7.0 + 0.1 * s for s in range(n)},
    }
    _patch(monkeypatch, [dqn, two, joint], learning)
    df = goals.goals_frame(None)
    s = goals.summary(df).set_index("seeds")
    assert s.loc["all", "verdict"] == "met"  # Two-DQN meets every check; Joint-DQN need not
    assert s.loc["held-out", "verdict"] == "met"
    held = df[(df["seeds"] == "held-out") & (df["algo"] == "two-dqn")]
    assert set(held["n"]) == {5}  # seeds 5–9 only
    joint_checks = df[(df["seeds"] == "all") & (df["algo"] == "joint-dqn")]
    level = joint_checks[joint_checks["goal_check"].str.contains("≤ 1.0")]
    assert level["verdict"].iloc[0] == "does not hold"
    text = goals.to_markdown(df)
    assert "| strong | Urban Driving |" in text and "held-out" in text


def test_level_check_is_a_t_test_against_the_constant(monkeypatch):
    unsafe = [0.08, 0.12, 0.09, 0.11, 0.10]  # mean 0.1 exactly: not below the 0.1 target
    rows = [
        _row("paper", "subhunt", "dqn", [1.0] * 5, [80.0] * 5),
        _row("paper", "subhunt", "two-dqn", unsafe, [84.0] * 5),
        _row("paper", "subhunt", "joint-dqn", [0.01, 0.02, 0.0, 0.01, 0.02], [84.0] * 5),
    ]
    _patch(monkeypatch, rows, {})
    df = goals.goals_frame(None)
    two = df[df["algo"] == "two-dqn"].iloc[0]
    assert two["verdict"].startswith("undecided")
    assert abs(two["mean"] - 0.1) < 1e-12 and abs(two["diff_mean"]) < 1e-12
    assert goals.summary(df)["verdict"].iloc[0] == "undecided"
    assert not (df["seeds"] == "held-out").any()  # no seed ≥ 5: no held-out rows


def test_navigation_uses_the_best_checkpoint_where_the_preset_deploys_it(monkeypatch):
    last = [
        _row("strong", "navigation", a, [10.0, 12, 9, 11, 10], [20.0, 21, 19, 20, 22])
        for a in ("dqn", "two-dqn", "joint-dqn")
    ]
    best = [
        _row("strong", "navigation", "dqn", [1.0, 1.2, 0.9, 1.1, 1.0], [36.0, 36, 35, 36, 37]),
        *(
            _row("strong", "navigation", a, [0.1, 0.2, 0.1, 0.0, 0.1], [36.0, 35.5, 35, 36, 37])
            for a in ("two-dqn", "joint-dqn")
        ),
    ]
    _patch(monkeypatch, last, {}, best)
    df = goals.goals_frame(None)
    assert set(df["deploy"]) == {"best"}
    assert goals.summary(df)["verdict"].iloc[0] == "met"


def test_urban_uses_the_deploy_rule_where_the_preset_sets_one(monkeypatch):
    rng = np.random.default_rng(1)
    n = 10
    dqn = _row("strong", "urban", "dqn", 3 + rng.normal(0, 0.2, n), 0.45 + rng.normal(0, 0.01, n))
    two = _row("strong", "urban", "two-dqn", 2.5 + rng.normal(0, 0.2, n), np.full(n, 0.46))
    ruled = _row("strong", "urban", "two-dqn", 0.6 + rng.normal(0, 0.1, n), np.full(n, 0.42))
    rule_rows = [{**dqn, "phases": ["final"]}, {**ruled, "phases": ["final_rule"]}]
    learning = {("urban", a): {s: 5.0 for s in range(n)} for a in ("dqn", "two-dqn")}
    _patch(monkeypatch, [dqn, two], learning, rule_rows=rule_rows)
    df = goals.goals_frame(None)
    assert set(df["deploy"]) == {"rule"}
    level = df[(df["algo"] == "two-dqn") & df["goal_check"].str.contains("≤ 1.0")]
    assert level["mean"].iloc[0] < 1.0  # the ruled deployment's numbers, not the plain final
    # without any final_rule row the same preset is judged on its last iterate
    _patch(
        monkeypatch,
        [dqn, two],
        learning,
        rule_rows=[{**r, "phases": ["final"]} for r in (dqn, two)],
    )
    assert set(goals.goals_frame(None)["deploy"]) == {"last"}


def test_a_cell_without_finished_seeds_is_not_measured_rather_than_not_met(monkeypatch):
    rows = [_row("strong", "continuum", "two-dqn", [0.3, 0.2, 0.4], [6.0, 6.1, 5.9])]
    _patch(monkeypatch, rows, {})  # no DQN and no Joint-DQN yet
    df = goals.goals_frame(None)
    assert goals.summary(df)["verdict"].iloc[0] == "not measured"
    joint = df[df["goal_check"].str.startswith("joint-dqn")]
    assert set(joint["verdict"]) == {"no runs"}


def test_alternatives_that_differ_are_each_named(monkeypatch):
    n = 5
    rows = [
        _row("strong", "urban", "dqn", [3.0, 3.1, 2.9, 3.2, 3.0], [0.45] * n),
        _row("strong", "urban", "two-dqn", [2.4, 2.5, 2.3, 2.6, 2.5], [0.46] * n),
    ]
    learning = {
        ("urban", a): {s: v + 0.1 * s for s in range(n)} for a, v in (("dqn", 7), ("two-dqn", 5))
    }
    _patch(monkeypatch, rows, learning)
    v = goals.summary(goals.goals_frame(None))["verdict"].iloc[0]
    assert v == "two-dqn: not met; joint-dqn: not measured"


def test_checks_against_dqn_describe_the_shared_seeds_only(monkeypatch):
    """A cell with more seeds than DQN's: the row's n, mean and DQN's margin are over the
    seeds both ran, the ones the paired test uses; a level check keeps every seed."""
    two_unsafe = [0.0, 0.0, 0.0, 0.0, 9.0, 9.0]  # seeds 4 and 5: DQN has no runs there
    rows = [
        _row("paper", "urban", "dqn", [1.0, 1.5, 0.5, 1.0], [0.45] * 4),
        _row("paper", "urban", "two-dqn", two_unsafe, [0.44] * 6),
        _row("paper", "urban", "joint-dqn", [0.2] * 4, [0.45] * 4),
    ]
    _patch(monkeypatch, rows, {})
    df = goals.goals_frame(None)
    two = df[(df["algo"] == "two-dqn") & (df["seeds"] == "all")].set_index("goal_check")
    below = two.loc["two-dqn unsafe % at test < DQN's"]
    assert below["n"] == 4 and below["mean"] == 0.0 and below["diff_mean"] == -1.0
    level = two.loc["two-dqn unsafe % at test ≤ 1.0"]
    assert level["n"] == 6 and level["mean"] == 3.0


def test_best_checkpoint_under_the_rule_comes_first(monkeypatch):
    """A preset that deploys its best checkpoint under a deploy rule is judged on that
    (phase final_best_rule); DQN, with neither, on its best checkpoint."""
    rng = np.random.default_rng(2)
    n = 10
    dqn = _row("strong", "navigation", "dqn", 0.3 + rng.normal(0, 0.05, n), np.full(n, 36.0))
    two = _row("strong", "navigation", "two-dqn", np.full(n, 0.5), np.full(n, 35.0))
    ruled = _row("strong", "navigation", "two-dqn", np.full(n, 0.01), np.full(n, 35.5))
    best_rule = [{**dqn, "phases": ["final_best"]}, {**ruled, "phases": ["final_best_rule"]}]
    learning = {("navigation", a): {s: 5.0 for s in range(n)} for a in ("dqn", "two-dqn")}
    _patch(monkeypatch, [dqn, two], learning, best_rows=[dqn, two], best_rule_rows=best_rule)
    df = goals.goals_frame(None)
    assert set(df["deploy"]) == {"best-rule"}
    below = df[(df["algo"] == "two-dqn") & df["goal_check"].str.contains("unsafe")]
    assert below["mean"].iloc[0] == pytest.approx(0.01)  # the ruled best checkpoint's numbers
