"""Deploying the best checkpoint: selection on checkpoint evaluations (later wins ties,
Two-DQN's last stage only), weights swapped in and restored, resumable state, and the
job's extra ``final_best`` rows leave the last iterate's ``final`` rows unchanged, and the
best checkpoint is kept as a policy of its own."""

import dataclasses
import sqlite3

import pandas as pd
import pytest
import torch

from safecli.config import expand_runs, load_experiments
from safecli.core.seeding import Stream, stream_seed
from safecli.domains import get_domain
from safecli.report.table1 import table1_frame
from safecli.runner.best import FINAL_BEST, BestCheckpoint
from safecli.runner.evaluation import evaluate
from safecli.runner.job import Job, run_job
from safecli.runner.policies import BEST, LAST, load_policy, policy_path
from safecli.runner.reevaluate import PolicyUnavailable, reevaluate
from safecli.store.engine import make_engine
from tests.tiny_runs import tiny_trainer


def _trainer(tiny_config, algo="two-dqn"):
    return tiny_trainer(tiny_config, "continuum", algo, [0, 1], 0.9)


def test_selection_swap_and_state(tiny_config):
    trainer = _trainer(tiny_config)
    best = BestCheckpoint(trainer)
    assert set(best.learners) == {"q", "p"}
    q = trainer.q.online.flat
    best.observe(0, 100, 1, 9.0)  # stage 1 of Two-DQN never counts
    assert best.steps == [None, None]
    snapshots = {}
    for step, ret in [(500, 1.0), (600, 3.0), (700, 3.0), (800, 2.0)]:
        q[0].add_(1.0)
        snapshots[step] = q[0].clone()
        best.observe(0, step, 2, ret)
    assert best.steps[0] == 700 and best.returns[0] == 3.0  # the later of a tie
    last = q.clone()
    with best.deployed(0) as t:
        assert torch.equal(t.q.online.flat[0], snapshots[700])
        assert torch.equal(t.q.online.flat[1], last[1])
    assert torch.equal(q, last)  # restored
    again = BestCheckpoint(trainer)
    again.load_state_dict(best.state_dict())
    assert again.steps == [700, None] and torch.equal(again.params["q"][0], snapshots[700])
    assert best.evaluate(1, lambda: {"x": 1}) is None  # nothing counted for seed 1
    assert best.evaluate(0, lambda: {"x": 1}) == {"x": 1, "best_step": 700}


def _finals(db):
    engine = make_engine(db)
    df = pd.read_sql("select run_id, phase, step, return_mean, unsafe from metrics", engine)
    engine.dispose()
    return df[df["phase"].str.startswith("final")].sort_values(["run_id", "phase"])


@pytest.mark.parametrize("algo", ["dqn"])
def test_job_writes_final_best_beside_an_unchanged_final(algo, tiny_config, tmp_path):
    exp = load_experiments(tiny_config)
    (spec,) = expand_runs(exp, ["continuum"], [algo], "tiny")
    with_best = dataclasses.replace(spec, train=dataclasses.replace(spec.train, deploy_best=True))
    assert with_best.config_hash != spec.config_hash
    out = {}
    for name, s in (("plain", spec), ("best", with_best)):
        db = f"sqlite:///{tmp_path}/{name}.db"
        outcome = run_job(Job(s, (0, 1), db, str(tmp_path / name)))
        assert outcome.error is None
        out[name] = _finals(db)
    plain, best = out["plain"], out["best"]
    assert set(plain["phase"]) == {"final"}
    pd.testing.assert_frame_equal(
        plain.reset_index(drop=True), best[best["phase"] == "final"].reset_index(drop=True)
    )
    kept = best[best["phase"] == FINAL_BEST]
    assert len(kept) == 2 and set(kept["step"]) <= {200, 400, 600}
    # Table 1 shows either deployment; runs without deploy_best have no "best" numbers
    engine = make_engine(f"sqlite:///{tmp_path}/best.db")
    last, top = table1_frame(engine, "last"), table1_frame(engine, "best")
    assert last["seeds"].tolist() == top["seeds"].tolist() == [2]
    assert top["return_mean"][0] == pytest.approx(kept["return_mean"].mean())
    engine.dispose()
    engine = make_engine(f"sqlite:///{tmp_path}/plain.db")
    assert table1_frame(engine, "best")["seeds"].tolist() == [0]
    engine.dispose()
    _assert_kept_best_policies_are_the_deployed_ones(tmp_path, kept)
    _assert_reevaluation_runs_the_network_asked_for(tmp_path, int(kept["run_id"].iloc[0]))


def _assert_kept_best_policies_are_the_deployed_ones(tmp_path, kept):
    """The best checkpoint is kept beside the last iterate (run-ID-best.pt) and acts as the
    policy its final_best row measured: same final-evaluation episodes, same numbers."""
    domain = get_domain("continuum")
    con = sqlite3.connect(tmp_path / "best.db")
    seeds = dict(con.execute("SELECT id, seed FROM runs").fetchall())
    con.close()
    for row in kept.itertuples():
        assert not policy_path(tmp_path / "plain", row.run_id, BEST).exists()
        policy = load_policy(policy_path(tmp_path / "best", row.run_id, BEST))
        assert policy.meta["steps"] == row.step
        seed = seeds[row.run_id]
        result = evaluate(
            domain,
            policy,
            100,
            stream_seed(seed, Stream.FINAL_EVAL),
            gamma=policy.meta["gamma"],
            options=policy.meta["options"],
        )
        assert result["unsafe"] == row.unsafe
        assert result["return_mean"] == pytest.approx(row.return_mean, rel=1e-9)


def _assert_reevaluation_runs_the_network_asked_for(tmp_path, run_id):
    """`safecli evaluate --deploy best` runs run-ID-best.pt and says so in its row; the
    default stays the last iterate (NULL); a run without the file is refused in one line."""
    engine = make_engine(f"sqlite:///{tmp_path}/best.db")
    rows = {
        which: reevaluate(engine, run_id, tmp_path / "best", episodes=50, checkpoint=which)
        for which in (LAST, BEST)
    }
    con = sqlite3.connect(tmp_path / "best.db")
    stored = dict(con.execute("SELECT id, checkpoint FROM evaluations").fetchall())
    seed = con.execute("SELECT seed FROM runs WHERE id = ?", (run_id,)).fetchone()[0]
    con.close()
    assert stored == {rows[LAST]["evaluation_id"]: None, rows[BEST]["evaluation_id"]: "best"}
    for which, row in rows.items():
        policy = load_policy(policy_path(tmp_path / "best", run_id, which))
        result = evaluate(
            get_domain("continuum"),
            policy,
            50,
            stream_seed(seed, Stream.REEVALUATION, 0),
            gamma=policy.meta["gamma"],
            options=policy.meta["options"],
        )
        assert (result["unsafe"], result["goal"]) == (row["unsafe"], row["goal"])
        assert result["return_mean"] == pytest.approx(row["return_mean"], rel=1e-12)
    engine.dispose()
    plain = make_engine(f"sqlite:///{tmp_path}/plain.db")
    with pytest.raises(PolicyUnavailable, match="deploy_best = true"):
        reevaluate(plain, run_id, tmp_path / "plain", episodes=50, checkpoint=BEST)
    plain.dispose()
