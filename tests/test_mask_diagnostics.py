"""Mask diagnostics: simulator clones, the learned-vs-VI rates, the look-back before
crashes, calibration bins, and ``safecli report mask`` end to end on a tiny run."""

from __future__ import annotations

import copy
import json
import sqlite3

import numpy as np
import pytest

from safecli.diagnostics import calibration, mask_quality, precrash
from safecli.diagnostics.trace import Trace
from safecli.domains import get_domain
from safecli.domains.base import GOAL, TIMEOUT, UNSAFE, RowRNG

DOMAINS = ("continuum", "subhunt", "navigation", "urban")


@pytest.mark.parametrize("name", DOMAINS)
def test_clone_restarts_rows_exactly_and_leaves_the_parent_alone(name):
    domain = get_domain(name)
    sim = domain.make_sim(3, evaluation=True)
    gens = [np.random.default_rng(s) for s in (1, 2, 3)]
    rng = RowRNG(gens, 3)
    sim.reset(rng)
    act = np.random.default_rng(9)
    for _ in range(2):
        sim.step(act.integers(0, sim.n_actions, 3), rng)
    before = sim.get_state()
    rows = np.array([2, 0, 2])
    clone = sim.clone(rows)
    crng = RowRNG([copy.deepcopy(gens[r]) for r in rows], 3)
    actions = act.integers(0, sim.n_actions, (4, 3))
    for a in actions:
        clone.step(a[rows], crng)
    for k, v in before.items():  # stepping the clone did not move the parent
        np.testing.assert_array_equal(sim.state[k], v)
    for a in actions:
        sim.step(a, rng)
    for k in sim.state:  # copies of one row, same draws, same actions: the same states
        np.testing.assert_array_equal(clone.state[k], sim.state[k][rows])


def _trace(p, action, episode, t, outcome, length, fallback=None) -> Trace:
    d = len(action)
    return Trace(
        episode=np.asarray(episode),
        t=np.asarray(t),
        action=np.asarray(action),
        p_safe=np.asarray(p, float),
        fallback=np.zeros(d, bool) if fallback is None else np.asarray(fallback),
        state={"start_terminal": np.zeros(d, bool), "pos": np.full((d, 2), 5.0)},
        outcome=np.asarray(outcome),
        length=np.asarray(length),
        max_steps=100,
    )


def test_false_safe_and_false_unsafe_are_shares_of_the_pairs_vi_calls_unsafe_and_safe():
    # 2 decisions × 2 actions; θ = 0.5. VI unsafe pairs: (0,1), (1,0), (1,1); safe: (0,0).
    learned = [[0.9, 0.9], [0.9, 0.1]]
    vi = np.array([[0.9, 0.1], [0.1, 0.1]])
    tr = _trace(learned, [0, 0], [0, 0], [0, 1], [GOAL], [2])
    out = mask_quality.compare_with_vi(tr, vi, 0.5, "continuum")
    assert (out["false_safe"], out["vi_unsafe_pairs"]) == (2, 3)
    assert out["false_safe_rate"] == pytest.approx(2 / 3)
    assert (out["false_unsafe"], out["vi_safe_pairs"]) == (0, 1)
    assert out["vi_fallback_rate"] == 0.5  # decision 1: no action reaches θ under VI
    assert out["taken_vi_unsafe_rate"] == 0.5
    by_k = {b["bin"]: b for b in out["by_before_end"]}
    assert by_k["1"]["false_safe"] == 1 and by_k["2"]["false_safe"] == 1


def test_look_back_counts_the_actions_that_passed_the_mask_before_an_unsafe_end():
    # Episode 0 unsafe after 3 decisions (its last action failed θ), episode 1 a goal.
    p = [[0.99, 0.2], [0.99, 0.2], [0.3, 0.2], [0.99, 0.99]]
    tr = _trace(p, [0, 0, 0, 1], [0, 0, 0, 1], [0, 1, 2, 0], [UNSAFE, GOAL], [3, 1])
    rows = precrash.allowed_before_crash(tr, 0.9, k_max=4)
    assert [r["episodes"] for r in rows] == [1, 1, 1, 0]
    assert [r["allowed"] for r in rows[:3]] == [0, 1, 1]
    assert np.isnan(rows[3]["allowed_share"])


def test_calibration_bins_pool_rollouts_with_wilson_intervals():
    r = calibration.Rollouts(
        decision=np.arange(3),
        action=np.zeros(3, int),
        p_learned=np.array([0.3, 0.995, 1.0]),
        goals=np.array([1, 9, 10]),
        unsafe=np.array([9, 1, 0]),
        timeouts=np.zeros(3, int),
        rollouts=10,
    )
    table = calibration.calibration_table(r)
    assert [b["bin"] for b in table] == ["[0, 0.5)", "[0.99, 0.999)", "[0.999, 1]"]
    assert table[0]["success_rate"] == 0.1 and table[0]["unsafe_rate"] == 0.9
    top = table[2]
    assert top["success_rate"] == 1.0 and top["wilson_hi"] == 1.0 and top["wilson_lo"] < 0.75
    pooled = calibration.pool_rollouts([calibration.rollouts_json(r)] * 2)
    assert calibration.calibration_table(pooled)[1]["rollouts"] == 20


def test_rollouts_from_a_hopeless_state_fail_and_from_next_to_a_goal_succeed():
    from safecli.diagnostics.policy import PolicyView

    class Towards:  # a "policy" whose P_safe prefers action 0 (+x) everywhere
        theta, masked, mask = 0.5, True, "network"

        def p_safe(self, obs, state):
            return np.tile([0.9, 0.1, 0.1, 0.1], (len(obs), 1))

        def __call__(self, obs, state):
            return np.zeros(len(obs), int), {"fallback": np.zeros(len(obs), bool)}

    domain = get_domain("continuum")
    # Row 0 just left of the +10 goal disc (8.5, 2.5); row 1 just left of the −10 disc.
    state = {
        "pos": np.array([[7.95, 2.5], [2.95, 2.5]]),
        "t": np.zeros(2, np.int64),
        "start_terminal": np.zeros(2, bool),
    }
    tr = Trace(
        np.arange(2),
        np.zeros(2, int),
        np.zeros(2, int),
        np.full((2, 4), 0.9),
        np.zeros(2, bool),
        state,
        np.array([GOAL, UNSAFE]),
        np.ones(2, int),
        100,
    )
    r = calibration.rollout(
        domain, PolicyView(Towards()), tr, np.arange(2), np.zeros(2, int), 20, 0
    )
    # Motion noise (σ = 0.5) makes neither certain; seeded, so exact, but the test only
    # asks for the order a working restart must give.
    assert r.goals[0] > 2 * r.goals[1] and r.unsafe[1] > 2 * r.unsafe[0]
    assert (r.goals + r.unsafe + r.timeouts == 20).all()


def test_the_trace_is_the_runners_evaluation_step_for_step(tmp_path):
    from safecli.diagnostics.policy import PolicyView
    from safecli.diagnostics.trace import record
    from safecli.runner.evaluation import evaluate

    class Fixed:  # a deterministic masked "policy": argmax of a fixed linear P_safe
        theta, masked, mask = 0.5, True, "network"

        def p_safe(self, obs, state):
            return 1 / (1 + np.exp(-obs @ np.array([[1, -1, 0.5, -0.5], [0.2, 0.1, -1, 1]])))

        def __call__(self, obs, state):
            p = self.p_safe(obs, state)
            return p.argmax(-1), {"fallback": (p < 0.5).all(-1), "removed": (p < 0.5).sum(-1)}

    domain = get_domain("continuum")
    tr = record(domain, PolicyView(Fixed()), 200, 7)
    ev = evaluate(domain, Fixed(), 200, 7, gamma=0.95)
    assert int((tr.outcome == UNSAFE).sum()) == ev["unsafe"]
    assert int((tr.outcome == GOAL).sum()) == ev["goal"]
    assert int((tr.outcome == TIMEOUT).sum()) == ev["timeout"]
    assert tr.decisions == int(tr.length.sum())
    assert tr.fallback.mean() == pytest.approx(ev["mask_fallback_rate"])


@pytest.fixture(scope="module")
def trained_db(tmp_path_factory):
    """Navigation has no model, so no value iteration is solved here (seconds, not minutes);
    the VI comparison is exercised by the in-process test below."""
    from tests.conftest import TINY_TOML, run_cli

    tmp = tmp_path_factory.mktemp("mask")
    cfg = tmp / "experiments.toml"
    cfg.write_text(TINY_TOML)
    db = tmp / "m.db"
    res = run_cli(
        "run",
        "--env",
        "navigation",
        "--algo",
        "dqn,two-dqn",
        "--preset",
        "tiny",
        "--seed",
        "0",
        "--seed",
        "1",
        "-q",
        "--db",
        f"sqlite:///{db}",
        "--config",
        str(cfg),
    )
    assert res.returncode == 0, res.stderr
    return db


def test_report_mask_diagnoses_every_kept_masked_policy(trained_db, tmp_path):
    from tests.conftest import run_cli

    out = tmp_path / "out"
    res = run_cli(
        "report",
        "mask",
        "--db",
        f"sqlite:///{trained_db}",
        "--out",
        str(out),
        "--env",
        "navigation",
        "--episodes",
        "30",
        "--pairs",
        "12",
        "--rollouts",
        "4",
    )
    assert res.returncode == 0, res.stderr
    data = json.loads((out / "mask.json").read_text())
    (cell,) = data["cells"]  # DQN has no mask: only Two-DQN is diagnosed
    assert cell["algo"] == "two-dqn" and [r["kept"] for r in cell["runs"]] == [True, True]
    pooled = cell["pooled"]
    assert pooled["seeds"] == 2 and pooled["episodes"] == 60
    assert "vs_vi" not in pooled  # no model of Navigation
    assert sum(b["pairs"] for b in pooled["calibration"]) == 24
    assert sum(b["rollouts"] for b in pooled["calibration"]) == 24 * 4
    assert [r["k"] for r in pooled["before_crash"]] == [1, 2, 3, 4, 5]
    assert (out / "mask_calibration.png").stat().st_size > 0
    assert "## Navigation / Two-DQN" in (out / "mask.md").read_text()


def test_vi_comparison_of_a_kept_policy_pools_over_seeds(trained_db):
    from safecli.diagnostics.cells import pool_cell
    from safecli.diagnostics.diagnose import Budget, diagnose
    from safecli.diagnostics.policy import PolicyView
    from safecli.runner.policies import load_run_policy

    class Half:  # a "model" that calls every action 50 % safe: all pairs VI-unsafe at θ
        def p_safe(self, state):
            return np.full((len(state["t"]), 4), 0.5)

    con = sqlite3.connect(trained_db)
    (run_id,) = con.execute("SELECT id FROM runs WHERE algo = 'two-dqn' AND seed = 0").fetchone()
    con.close()
    view = PolicyView(load_run_policy(run_id, f"sqlite:///{trained_db}"))
    assert view.learned_mask
    d = diagnose(
        get_domain("navigation"),
        view,
        0,
        truth=Half(),
        budget=Budget(episodes=10, pairs=5, rollouts=2),
    )
    v = d["vs_vi"]
    assert v["vi_safe_pairs"] == 0 and v["vi_fallback_rate"] == 1.0
    assert v["false_safe"] == v["pairs"] - round(v["pairs"] * (1 - v["allowed_per_state"] / 4))
    both = pool_cell([d, d])
    assert both["vs_vi"]["false_safe"] == 2 * v["false_safe"]
    assert both["vs_vi"]["false_safe_rate"] == pytest.approx(v["false_safe_rate"])


def test_report_mask_of_best_checkpoints_names_the_runs_that_kept_none(trained_db, tmp_path):
    from tests.conftest import run_cli

    out = tmp_path / "out"
    args = ("--db", f"sqlite:///{trained_db}", "--out", str(out), "--env", "navigation")
    res = run_cli("report", "mask", *args, "--deploy", "best", "--episodes", "5")
    assert res.returncode == 0, res.stderr
    data = json.loads((out / "mask.json").read_text())
    assert data["checkpoint"] == "best"
    (cell,) = data["cells"]  # these runs did not deploy_best: no best checkpoint was kept
    assert [r["kept"] for r in cell["runs"]] == [False, False]
    md = (out / "mask.md").read_text()
    assert "kept best checkpoint" in md and "Seeds without a kept policy" in md


@pytest.mark.parametrize(
    "args",
    [
        ("--pairs", "0"),
        ("--env", "nowhere"),
        ("--env", "continuum", "--rollouts", "-1"),
        ("--deploy", "rule"),
    ],
)
def test_report_mask_rejects_bad_input_in_one_line(args, tmp_path):
    from tests.conftest import run_cli

    out = tmp_path / "out"
    res = run_cli(
        "report", "mask", "--db", f"sqlite:///{tmp_path / 'x.db'}", "--out", str(out), *args
    )
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_env_is_refused_outside_report_mask(tmp_path):
    from tests.conftest import run_cli

    res = run_cli("report", "table1", "--db", f"sqlite:///{tmp_path / 'x.db'}", "--env", "urban")
    assert res.returncode == 2 and "mask" in res.stderr
