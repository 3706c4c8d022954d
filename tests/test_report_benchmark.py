"""``report benchmark`` on a database written by hand (numbers known in advance), and the
generic ``sweep``'s runs and bad input."""

import json

import numpy as np
import pandas as pd
import pytest

from safecli.report import benchmark as bm
from safecli.report.reference import REFERENCES
from safecli.store import runs as store
from safecli.store.engine import make_engine
from tests.conftest import run_cli

REF = REFERENCES["subhunt"]
GOOD = REF.random + 0.95 * (REF.best - REF.random)  # above the 90 % threshold
BAD = REF.random


def _add(engine, algo, knobs, seeds, final, learn_unsafe, curve):
    """Runs of one variant: final (return, unsafe of 100); 2 rollout checkpoints of 10
    episodes each with ``learn_unsafe`` unsafe ones in total; train evaluations ``curve``."""
    ident = {"format": 1, "env": "subhunt", "algo": algo, "theta": None, "algo_settings": knobs}
    h = str(abs(hash(json.dumps(ident, sort_keys=True))))[:16]
    ids = store.register_runs(
        engine, config_hash=h, seeds=seeds, env="subhunt", algo=algo, theta=None,
        preset="benchmark", config_json=json.dumps(ident), total_steps=200, provenance={},
    )  # fmt: skip
    rows = []
    for s, run_id in ids.items():
        ret, unsafe = final[s]
        base = {"run_id": run_id, "stage": 1, "goal": 0, "timeout": 0, "started_terminal": 0}
        rows.append({**base, "step": 200, "phase": "final", "episodes": 100, "unsafe": unsafe,
                     "return_mean": ret})  # fmt: skip
        for k, step in enumerate((100, 200)):
            u = learn_unsafe[s] if k == 0 else 0
            rows.append({**base, "step": step, "phase": "rollout", "episodes": 10, "unsafe": u})
            rows.append({**base, "step": step, "phase": "train", "episodes": 5, "unsafe": 0,
                         "return_mean": curve[s][k]})  # fmt: skip
    store.upsert_metrics(engine, rows)
    store.claim_runs(engine, list(ids.values()))
    store.finish_runs(engine, list(ids.values()), 1.0)


@pytest.fixture
def engine(tmp_path):
    e = make_engine(f"sqlite:///{tmp_path / 'b.db'}")
    seeds = [0, 1, 2]
    _add(e, "dqn", {}, seeds, {0: (60, 10), 1: (62, 12), 2: (64, 14)}, {0: 5, 1: 5, 2: 5},
         {0: (BAD, GOOD), 1: (BAD, BAD), 2: (GOOD, GOOD)})  # fmt: skip
    _add(e, "penalty-dqn", {"penalty": 0.0}, seeds, {0: (60, 10), 1: (62, 12), 2: (64, 14)},
         {0: 5, 1: 5, 2: 5}, {0: (BAD, BAD), 1: (BAD, BAD), 2: (BAD, BAD)})  # fmt: skip
    _add(e, "penalty-dqn", {"penalty": 50.0}, seeds, {0: (50, 1), 1: (52, 2), 2: (54, 3)},
         {0: 1, 1: 2, 2: 3}, {0: (GOOD, GOOD), 1: (GOOD, GOOD), 2: (BAD, GOOD)})  # fmt: skip
    _add(e, "lagrangian-dqn", {"budget": 0.05}, seeds, {0: (40, 20), 1: (41, 20), 2: (42, 20)},
         {0: 9, 1: 9, 2: 9}, {0: (BAD, BAD), 1: (BAD, BAD), 2: (BAD, BAD)})  # fmt: skip
    yield e
    e.dispose()


def test_variants_numbers_and_front(engine):
    preset, df = bm.seed_frame(engine)
    assert preset == "benchmark"
    t = bm.variant_table(df).set_index("variant")
    assert set(t.index) == {
        "DQN", "Penalty DQN (penalty=0.0)", "Penalty DQN (penalty=50.0)", "Lagrangian DQN"
    }  # fmt: skip
    r = t.loc["Penalty DQN (penalty=50.0)"]
    assert r.return_mean == pytest.approx(52) and r.unsafe_test == pytest.approx(2)
    assert r.unsafe_learn == pytest.approx(100 * 2 / 20)  # pooled over both checkpoints
    # Student-t over 3 seeds: 52 ± t(0.975, 2)·1/√3
    half = 4.302652729911275 * 2.0 / np.sqrt(3)
    assert r.return_mean_ci == pytest.approx([52 - half, 52 + half])
    # episodes to 90 %: seeds 0, 1 reach it at the first checkpoint (10 episodes), seed 2 at
    # the second (20); DQN: seed 0 at 20, seed 2 at 10, seed 1 never.
    assert r.episodes_to_reach == pytest.approx(40 / 3) and r.reached == "3/3"
    d = t.loc["DQN"]
    assert d.episodes_to_reach == pytest.approx(15) and d.reached == "2/3"
    assert np.isnan(t.loc["Lagrangian DQN"].episodes_to_reach)
    # front: DQN and penalty 0 (same means) and penalty 50; Lagrangian is dominated
    assert not t.loc["Lagrangian DQN", "front_unsafe_test"]
    assert t.loc["Penalty DQN (penalty=50.0)", "front_unsafe_test"]
    assert t.loc["DQN", "front_unsafe_test"]


def _hash(df, variant):
    return df.loc[df["variant"] == variant, "config_hash"].iloc[0]


def test_across_domains_against_dqn(engine):
    """Each method at its own settings (the planned variant) against DQN."""
    _, df = bm.seed_frame(engine)
    planned = {_hash(df, "DQN"), _hash(df, "Penalty DQN (penalty=50.0)")}
    agg = bm.across_domains(df, planned).set_index("variant")
    assert list(agg.index) == ["DQN", "Penalty DQN", "Lagrangian DQN"]
    assert pd.isna(agg.loc["DQN", "return_poi_dqn"])
    # every seed of the penalty-50 variant is safer than every DQN seed, none has more return
    assert agg.loc["Penalty DQN", "safe_poi_dqn"] == pytest.approx(1.0)
    assert agg.loc["Penalty DQN", "return_poi_dqn"] == pytest.approx(0.0)
    lo, hi = agg.loc["DQN", "safe_iqm_ci"]
    assert lo <= agg.loc["DQN", "safe_iqm"] <= hi
    # planned as penalty 0 instead: the same returns as DQN, P(better) = 1/2
    planned = {_hash(df, "DQN"), _hash(df, "Penalty DQN (penalty=0.0)")}
    agg = bm.across_domains(df, planned).set_index("variant")
    assert agg.loc["Penalty DQN", "return_poi_dqn"] == pytest.approx(0.5)


def test_across_domains_keeps_dqn_when_dqn_is_swept(engine):
    """A sweep of one of DQN's own knobs gives DQN two variants: the planned one stays the
    baseline; with nothing planned, a method with several variants is left out rather than
    one of them picked at random (DQN with it: no P(improvement) then)."""
    _add(engine, "dqn", {"lr": 0.01}, [0, 1, 2], {0: (0, 90), 1: (1, 90), 2: (2, 90)},
         {0: 9, 1: 9, 2: 9}, {0: (BAD, BAD), 1: (BAD, BAD), 2: (BAD, BAD)})  # fmt: skip
    _, df = bm.seed_frame(engine)
    assert df["variant"].str.startswith("DQN (").sum() == 6
    own_dqn = df.loc[(df["algo"] == "dqn") & (df["return_mean"] >= 60), "config_hash"].iloc[0]
    planned = {own_dqn, _hash(df, "Penalty DQN (penalty=50.0)")}
    agg = bm.across_domains(df, planned).set_index("variant")
    assert agg.loc["Penalty DQN", "safe_poi_dqn"] == pytest.approx(1.0)  # against lr 1e-3
    bare = bm.across_domains(df, set()).set_index("variant")
    assert list(bare.index) == ["Lagrangian DQN"]
    assert pd.isna(bare.loc["Lagrangian DQN", "return_poi_dqn"])


def test_preset_cells_are_the_runs_hashes(tmp_path, tiny_config):
    """The re-plan names the very hashes `run` stores (so `report benchmark` finds the
    preset's own variants), and a missing file or preset gives none."""
    url = f"sqlite:///{tmp_path / 'p.db'}"
    r = run_cli("run", "--env", "subhunt", "--algo", "dqn,penalty-dqn", "--preset", "tiny",
                "--config", str(tiny_config), "--db", url, "--dry-run", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    planned = {c["config_hash"] for c in json.loads(r.stdout)["jobs"]}
    got = bm.preset_cells("tiny", ["subhunt"], ["dqn", "penalty-dqn"], tiny_config)
    assert got == planned and len(got) == 2
    assert bm.preset_cells("nope", ["subhunt"], ["dqn"], tiny_config) == set()
    assert bm.preset_cells("tiny", ["subhunt"], ["dqn"], tmp_path / "missing.toml") == set()


def test_paired_differences_from_dqn(engine):
    """Δ vs DQN over shared seeds: penalty 50 returns exactly 10 less on every seed; its
    unsafe % is 9, 10, 11 points lower (mean −10 ± t(0.975, 2)·1/√3); DQN's own row has
    no difference from itself."""
    _, df = bm.seed_frame(engine)
    planned = {_hash(df, "DQN")}
    t = bm.paired_with_dqn(df, bm.variant_table(df), planned).set_index("variant")
    r = t.loc["Penalty DQN (penalty=50.0)"]
    assert r.d_return == pytest.approx(-10) and r.d_return_ci == pytest.approx([-10, -10])
    half = 4.302652729911275 / np.sqrt(3)
    assert r.d_unsafe_test == pytest.approx(-10)
    assert r.d_unsafe_test_ci == pytest.approx([-10 - half, -10 + half])
    assert t.loc["DQN", "d_return"] is None
    assert t.loc["Penalty DQN (penalty=0.0)", "d_return"] == pytest.approx(0)


def test_pareto_front_rule():
    import pandas as pd

    r = pd.Series([1.0, 2.0, 2.0, 0.5, np.nan])
    u = pd.Series([1.0, 3.0, 4.0, 0.0, 0.0])
    assert list(bm.pareto_front(r, u).index) == [0, 1, 3]


def test_report_benchmark_cli(engine, tmp_path):
    url = str(engine.url)
    r = run_cli("report", "benchmark", "--db", url, "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    assert "| Penalty DQN (penalty=50.0) | 3 |" in r.stdout
    bad = run_cli("report", "benchmark", "--db", url, "--out", str(tmp_path / "r2"),
                  "--config", str(tmp_path / "missing.toml"))  # fmt: skip
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert not (tmp_path / "r2").exists()
    names = {p.name for p in (tmp_path / "rep").iterdir()}
    assert {"benchmark.md", "benchmark.json", "benchmark.png", "benchmark.pdf"} <= names


def test_sweep_lists_one_cell_per_value_and_the_reference(tmp_path, tiny_config):
    db = f"sqlite:///{tmp_path / 's.db'}"
    base = ("sweep", "continuum", "--preset", "tiny", "--config", str(tiny_config), "--db", db)
    r = run_cli(*base, "--param", "penalty", "--values", "0,5", "--dry-run")
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stdout.splitlines() if x.startswith("continuum/")]
    assert sorted(x.split()[0] for x in lines) == ["continuum/dqn", *["continuum/penalty-dqn"] * 2]
    assert "penalty=5.0" in r.stderr  # each swept cell named with its value


def test_sweep_takes_exact_seeds_for_a_held_out_check(tmp_path, tiny_config):
    db = f"sqlite:///{tmp_path / 's.db'}"
    base = ("sweep", "continuum", "--preset", "tiny", "--config", str(tiny_config), "--db", db)
    r = run_cli(*base, "--param", "penalty", "--values", "0,5", "--seed", "5", "--seed", "7",
                "--dry-run")  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stdout.splitlines() if x.startswith("continuum/")]
    assert len(lines) == 3 and all("seeds [5, 7]:" in x for x in lines), lines
    bad = run_cli(*base, "--param", "penalty", "--values", "0", "--seed", "-1")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


@pytest.mark.parametrize(
    "args,msg",
    [
        (("--param", "pnalty", "--values", "1"), "unknown knob 'pnalty'"),
        (("--param", "penalty", "--values", "1,x"), "'x' is not a float"),
        (("--param", "penalty", "--values", "1,1"), "given twice"),
        (("--param", "budget", "--values", "2"), "budget must be in [0, 1], got 2.0"),
        (("--param", "omega", "--values", "0.7", "--algos", "dqn"), "none of the algorithms"),
        (("--param", "theta", "--values", "1.5"), "θ must be in [0, 1]"),
    ],
)
def test_sweep_bad_input_one_line_exit_2(tmp_path, tiny_config, args, msg):
    db_file = tmp_path / "s.db"
    r = run_cli("sweep", "continuum", "--preset", "tiny", "--config", str(tiny_config),
                "--db", f"sqlite:///{db_file}", *args)  # fmt: skip
    assert r.returncode == 2 and msg in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not db_file.exists()
