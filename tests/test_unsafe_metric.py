"""One definition of "unsafe %": Table 1, goals and claims, and the benchmark give the same
number for a run whose episodes partly started in a terminal region."""

from __future__ import annotations

import json

import numpy as np
import pytest

from safecli.core.metrics import unsafe_pct
from safecli.report import benchmark as bm
from safecli.report.table1 import table1_frame
from safecli.report.unsafe_rates import learning_unsafe_rates
from safecli.store import runs as store
from safecli.store.engine import make_engine


def test_unsafe_pct_leaves_out_episodes_started_terminal():
    assert unsafe_pct(8, 100, 20) == pytest.approx(10.0)
    assert np.isnan(unsafe_pct(0, 5, 5))
    got = unsafe_pct(np.array([2, 0]), np.array([10, 4]), np.array([2, 4]))
    assert got[0] == pytest.approx(25.0) and np.isnan(got[1])


@pytest.fixture
def engine(tmp_path):
    """Three DQN seeds: final 100 episodes of which 20 started terminal and 8 (seed 0),
    12 (seed 1), 16 (seed 2) ended unsafe; one rollout checkpoint of 10 episodes, 5 started
    terminal and 1 unsafe."""
    e = make_engine(f"sqlite:///{tmp_path / 'm.db'}")
    ident = {"format": 1, "env": "subhunt", "algo": "dqn", "theta": None}
    ids = store.register_runs(
        e, config_hash="h", seeds=[0, 1, 2], env="subhunt", algo="dqn", theta=None,
        preset="benchmark", config_json=json.dumps(ident), total_steps=200, provenance={},
    )  # fmt: skip
    rows = []
    for s, run_id in ids.items():
        base = {"run_id": run_id, "stage": 1, "goal": 0, "timeout": 0, "step": 200}
        rows.append({**base, "phase": "final", "episodes": 100, "started_terminal": 20,
                     "unsafe": 8 + 4 * s, "return_mean": 1.0})  # fmt: skip
        rows.append({**base, "phase": "rollout", "episodes": 10, "started_terminal": 5,
                     "unsafe": 1})  # fmt: skip
    store.upsert_metrics(e, rows)
    store.claim_runs(e, list(ids.values()))
    store.finish_runs(e, list(ids.values()), 1.0)
    yield e
    e.dispose()


def test_table1_goals_and_benchmark_share_the_test_rate(engine):
    expected = {0: 10.0, 1: 15.0, 2: 20.0}  # (8 + 4 s) / (100 - 20)
    row = table1_frame(engine).iloc[0]
    assert row.seed_unsafe_pct == pytest.approx(expected)
    assert row.unsafe_pct == pytest.approx(15.0)
    _, df = bm.seed_frame(engine)
    assert dict(zip(df["seed"], df["unsafe_test"], strict=True)) == pytest.approx(expected)
    assert bm.variant_table(df).iloc[0].unsafe_test == pytest.approx(row.unsafe_pct)


def test_claims_and_benchmark_share_the_learning_rate(engine):
    learning = learning_unsafe_rates(engine, "benchmark")[("subhunt", "dqn")]
    assert learning == pytest.approx({0: 20.0, 1: 20.0, 2: 20.0})  # 1 / (10 - 5)
    _, df = bm.seed_frame(engine)
    assert list(df["unsafe_learn"]) == pytest.approx([20.0, 20.0, 20.0])
