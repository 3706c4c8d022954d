"""`report confirmation`: a committed plan's checks, decided by both tests under Holm."""

from __future__ import annotations

import itertools
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from safecli.report import confirmation as cf

REPO = Path(__file__).resolve().parents[1]


def _brute_wilcoxon(d) -> float:
    """P(W+ ≥ observed) over every sign pattern, ranks of |d| with ties at mid-ranks."""
    d = np.asarray([v for v in d if v != 0.0])
    ranks = stats.rankdata(np.abs(d))
    observed = ranks[d > 0].sum()
    sums = [
        sum(r for r, s in zip(ranks, signs, strict=True) if s)
        for signs in itertools.product([0, 1], repeat=len(d))
    ]
    return float(np.mean(np.array(sums) >= observed - 1e-9))


def test_wilcoxon_equals_scipy_exact_without_ties_and_enumeration_with_them():
    rng = np.random.default_rng(3)
    for _ in range(5):
        d = rng.normal(0.4, 1.0, 11)
        expected = stats.wilcoxon(d, alternative="greater", method="exact").pvalue
        assert cf.wilcoxon_p(d) == pytest.approx(expected, abs=1e-12)
    tied = np.array([1.0, 1.0, -1.0, 2.0, 0.0, 2.0, -0.5, 3.0, 1.0])  # ties and a zero
    assert cf.wilcoxon_p(tied) == pytest.approx(_brute_wilcoxon(tied), abs=1e-12)
    assert cf.wilcoxon_p(np.full(20, 0.1)) == pytest.approx(2.0**-20)
    assert cf.wilcoxon_p(np.zeros(5)) == 1.0


def test_t_p_on_degenerate_effects():
    assert cf.t_p(np.full(5, 0.2)) == 0.0  # no spread, all in the claimed direction
    assert cf.t_p(np.full(5, -0.2)) == 1.0
    assert cf.t_p(np.zeros(5)) == 1.0
    assert cf.t_p(np.array([1.0])) == 1.0
    x = np.array([0.3, 0.1, 0.5, -0.1, 0.4])
    assert cf.t_p(x) == pytest.approx(stats.ttest_1samp(x, 0, alternative="greater").pvalue)


def test_holm_matches_the_step_down_by_hand():
    # sorted: 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, then 0.04·1 kept at 0.06
    assert cf.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert cf.holm([0.5, 1.0]) == [1.0, 1.0]


PLAN = """
[plan]
name = "toy"
preset = "paper"
seeds = ["10-13", 14]
alpha = 0.05

[[checks]]
id = "safer"
claim = "claim 1"
env = "continuum"
algo = "two-dqn"
metric = "unsafe"
direction = "lower"
against = "dqn"

[[checks]]
id = "level"
claim = "goal"
env = "continuum"
algo = "two-dqn"
metric = "unsafe"
direction = "lower"
against = "1.0"

[[checks]]
id = "return"
claim = "claim 3"
env = "continuum"
algo = "two-dqn"
metric = "return"
direction = "higher"
against = "dqn"
margin = 0.05

[[checks]]
id = "later"
claim = "claim 1"
env = "urban"
algo = "two-dqn"
metric = "unsafe"
direction = "lower"
against = "dqn"

[[goals]]
env = "continuum"
text = "Two-DQN below 1 %"
alternatives = [["level", "safer"]]
"""


def _plan(tmp_path: Path, text: str = PLAN) -> Path:
    path = tmp_path / "plan.toml"
    path.write_text(textwrap.dedent(text))
    return path


def _frame(cells: dict[tuple[str, str], tuple[list[float], list[float]]], seeds, extra=()):
    """Final-evaluation rows (1000 episodes each) per (env, algo): unsafe %, returns."""
    rows = []
    run = 0
    for (env, algo), (unsafe, returns) in cells.items():
        for seed, u, r in zip(seeds, unsafe, returns, strict=True):
            run += 1
            rows.append(
                {
                    "run_id": run,
                    "phase": "final",
                    "episodes": 1000,
                    "started_terminal": 0,
                    "unsafe": int(round(u * 10)),
                    "return_mean": r,
                    "goal_steps_mean": 10.0,
                    "env": env,
                    "algo": algo,
                    "theta": None if algo == "dqn" else 0.99,
                    "seed": seed,
                    "status": "finished",
                    "config_hash": f"{env}-{algo}",
                    "preset": "paper",
                }
            )
    return pd.DataFrame(rows + list(extra))


def test_a_plan_is_decided_as_written_and_a_missing_cell_is_pending(tmp_path, monkeypatch):
    seeds = [10, 11, 12, 13, 14]
    df = _frame(
        {
            ("continuum", "dqn"): ([3.0, 3.1, 2.9, 3.2, 3.0], [6.0, 6.1, 5.9, 6.0, 6.0]),
            ("continuum", "two-dqn"): ([0.5, 0.6, 0.4, 0.5, 0.7], [6.0, 6.0, 6.1, 5.9, 6.0]),
        },
        seeds,
        # a seed outside the plan, which must never be read
        extra=[
            {
                "run_id": 99,
                "phase": "final",
                "episodes": 1000,
                "started_terminal": 0,
                "unsafe": 900,
                "return_mean": 0.0,
                "goal_steps_mean": 1.0,
                "env": "continuum",
                "algo": "two-dqn",
                "theta": 0.99,
                "seed": 1,
                "status": "finished",
                "config_hash": "continuum-two-dqn",
                "preset": "paper",
            }
        ],
    )
    monkeypatch.setattr(cf, "metrics_frame", lambda engine, **kw: df)
    plan = cf.load_plan(_plan(tmp_path))
    assert plan.seeds == (10, 11, 12, 13, 14)
    out = cf.analyse(None, plan).set_index("id")
    assert set(out["n"]) == {5, 0}
    assert out.loc["later", "verdict"].startswith("pending (0 of 5")
    # five of five seeds in the claimed direction: the exact Wilcoxon p is 1/32, and Holm
    # over four checks multiplies it past α — the t test alone would have rejected.
    assert out.loc["safer", "p_wilcoxon"] == pytest.approx(1 / 32)
    assert out.loc["safer", "p_t"] < 0.001
    assert out.loc["safer", "p"] == pytest.approx(1 / 32)
    assert out.loc["safer", "verdict"] == "undecided"
    assert out.loc["level", "effect_mean"] == pytest.approx(1.0 - 0.54)
    s = cf.summary(plan, out.reset_index())
    assert set(s["verdict"]) <= {"undecided", "pending"}
    assert (s["what"] == "goal: Two-DQN below 1 %").sum() == 1


def test_twenty_seeds_hold_under_holm_and_an_opposite_effect_does_not_hold(tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    seeds = list(range(1000, 1020))
    plan_text = PLAN.replace('seeds = ["10-13", 14]', 'seeds = "1000-1019"')
    df = _frame(
        {
            ("continuum", "dqn"): (list(3 + rng.normal(0, 0.3, 20)), [6.0] * 20),
            ("continuum", "two-dqn"): (list(0.5 + rng.normal(0, 0.1, 20)), [4.0] * 20),
            ("urban", "dqn"): (list(3 + rng.normal(0, 0.3, 20)), [0.4] * 20),
            ("urban", "two-dqn"): (list(6 + rng.normal(0, 0.3, 20)), [0.4] * 20),
        },
        seeds,
    )
    monkeypatch.setattr(cf, "metrics_frame", lambda engine, **kw: df)
    out = cf.analyse(None, cf.load_plan(_plan(tmp_path, plan_text))).set_index("id")
    assert out.loc["safer", "verdict"] == "holds"
    assert out.loc["level", "verdict"] == "holds"
    assert out.loc["return", "verdict"] == "does not hold"  # 4.0 against 6.0 − 5 %
    assert out.loc["later", "verdict"] == "does not hold"  # Urban's cell is less safe
    assert (out["p_holm"] >= out["p"]).all()
    assert set(out["subset"]) == {"confirmation"}


def test_two_configurations_in_one_cell_are_refused(tmp_path, monkeypatch):
    df = _frame({("continuum", "two-dqn"): ([1.0] * 5, [1.0] * 5)}, [10, 11, 12, 13, 14])
    df.loc[0, "config_hash"] = "another"
    monkeypatch.setattr(cf, "metrics_frame", lambda engine, **kw: df)
    with pytest.raises(cf.PlanError, match="2 configurations"):
        cf.analyse(None, cf.load_plan(_plan(tmp_path)))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("[plan]", "[plan]\nextra = 1"), "unknown key"),
        (('seeds = ["10-13", 14]', 'seeds = ["13-10"]'), "not a seed"),
        (('metric = "return"', 'metric = "reward"'), "metric must be"),
        (('direction = "higher"', 'direction = "up"'), "lower or higher"),
        (('["level", "safer"]', '["level", "nope"]'), "unknown check"),
        (("alpha = 0.05", "alpha = 2"), "0 < alpha < 1"),
        (('id = "later"', 'id = "safer"'), "ids repeat"),
    ],
)
def test_a_bad_plan_is_one_line_naming_the_file(tmp_path, edit, message):
    path = _plan(tmp_path, PLAN.replace(*edit))
    with pytest.raises(cf.PlanError, match=message) as e:
        cf.load_plan(path)
    assert "\n" not in str(e.value) and str(path) in str(e.value)


def test_the_committed_plans_load_and_name_their_cells():
    for path in sorted((REPO / "reports").glob("*/plan.toml")):
        plan = cf.load_plan(path)
        assert plan.seeds == tuple(range(1000, 1020))  # the reserved confirmation seeds
        envs = {env for env, _ in plan.cells}
        assert {c.env for c in plan.checks} <= envs


def test_the_cli_wants_a_plan_and_refuses_a_bad_one_with_exit_2(tmp_path):
    from typer.testing import CliRunner

    from safecli.cli import app

    db = f"sqlite:///{tmp_path / 'x.db'}"
    run = lambda *a: CliRunner().invoke(app, ["report", *a, "--db", db])  # noqa: E731
    missing = run("confirmation")
    assert missing.exit_code == 2 and "needs --plan" in missing.output
    bad = run("confirmation", "--plan", str(_plan(tmp_path, PLAN.replace("[plan]", "[plan]\nx=1"))))
    assert bad.exit_code == 2 and "unknown key" in bad.output
    assert not (tmp_path / "x.db").exists()  # bad input creates nothing
    elsewhere = run("table1", "--plan", str(tmp_path / "plan.toml"))
    assert elsewhere.exit_code == 2 and "--plan applies to" in elsewhere.output
