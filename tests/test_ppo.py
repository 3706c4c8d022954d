"""The MaskablePPO algorithms (sb3-contrib): runs through `safecli run` into the store, a
kept policy `safecli evaluate` can use again, the same numbers twice, exact resume, the
learned shield's stage 1 being Two-DQN's, and the VI shield's effect on training."""

from __future__ import annotations

import io
import json
import sqlite3
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

pytest.importorskip("sb3_contrib")

from safecli.config import expand_runs, load_experiments  # noqa: E402
from safecli.core.seeding import Stream, stream_seed  # noqa: E402
from safecli.domains import get_domain  # noqa: E402
from safecli.groundtruth import load_or_solve  # noqa: E402
from safecli.runner import policies  # noqa: E402
from safecli.runner.evaluation import evaluate  # noqa: E402
from safecli.runner.job import Job, run_job  # noqa: E402
from safecli.store.paths import results_dir_for  # noqa: E402
from tests.conftest import TINY_TOML, run_cli  # noqa: E402
from tests.tiny_runs import tiny_trainer  # noqa: E402

PPO_KNOBS = {"ppo_n_steps": 64, "ppo_batch_size": 32, "ppo_n_epochs": 2}
TOML = TINY_TOML.replace("train_steps = 600", "train_steps = 256").replace(
    "checkpoint_every = 200", "checkpoint_every = 128"
).replace("stage1_steps = 400", "stage1_steps = 128") + "".join(
    f"\n[algos.{a}]\nppo_n_steps = 64\nppo_batch_size = 32\nppo_n_epochs = 2\n"
    for a in ("ppo", "ppo-vi-shield", "ppo-learned-shield")
)


@pytest.fixture
def ppo_config(tmp_path: Path) -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(TOML)
    return path


def _run(config: Path, algo: str, db: Path, env: str = "continuum"):
    args = ("run", "--env", env, "--preset", "tiny", "--algo", algo, "--config", str(config))
    return run_cli(*args, "--db", f"sqlite:///{db}", "-q")


def _rows(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as c:
        cols = [r[1] for r in c.execute("pragma table_info(metrics)")]
        keep = [k for k in cols if k not in ("id", "wall_seconds", "created_at")]
        return c.execute(f"select {', '.join(keep)} from metrics order by run_id, phase, step")\
            .fetchall()  # fmt: skip


def test_vi_shield_runs_into_the_store_and_its_kept_policy_re_evaluates(ppo_config, tmp_path):
    db = tmp_path / "r.db"
    r = _run(ppo_config, "ppo-vi-shield", db)
    assert r.returncode == 0, r.stderr
    with sqlite3.connect(db) as c:
        runs = c.execute("select id, seed, status, config_hash from runs order by seed").fetchall()
        phases = dict(c.execute("select phase, count(*) from metrics group by phase").fetchall())
        final = {
            row[0]: row[1:]
            for row in c.execute(
                "select run_id, goal, unsafe, timeout from metrics where phase = 'final'"
            )  # fmt: skip
        }
    assert [s for _, s, _, _ in runs] == [0, 1] and {st for _, _, st, _ in runs} == {"finished"}
    assert phases == {"rollout": 4, "train": 4, "final": 2}  # 2 checkpoints × 2 seeds
    results = results_dir_for(f"sqlite:///{db}")
    for run_id, seed, _, _ in runs:
        path = policies.policy_path(results, run_id)
        torch.load(path, weights_only=True)  # plain tensors, no pickle
        policy = policies.load_policy(path, results_dir=results)
        again = evaluate(
            get_domain("continuum"), policy, 100, stream_seed(seed, Stream.FINAL_EVAL),
            gamma=policy.meta["gamma"],
        )  # fmt: skip
        assert (again["goal"], again["unsafe"], again["timeout"]) == final[run_id]
    ev = run_cli("evaluate", str(runs[0][0]), "--json", "--db", f"sqlite:///{db}")
    assert ev.returncode == 0, ev.stderr
    assert json.loads(ev.stdout)["episodes"] == 100


def test_learned_shield_twice_gives_identical_metric_rows(ppo_config, tmp_path):
    (spec,) = expand_runs(load_experiments(ppo_config), ["continuum"], ["ppo-learned-shield"],
                          "tiny")  # fmt: skip
    dbs = [tmp_path / "a.db", tmp_path / "b.db"]
    for db in dbs:
        outcome = run_job(Job(spec, (0, 1), f"sqlite:///{db}", str(tmp_path / db.stem)))
        assert outcome.error is None
    assert _rows(dbs[0]) == _rows(dbs[1])
    with sqlite3.connect(dbs[0]) as c:
        steps = {r[0] for r in c.execute("select step from metrics where phase = 'train'")}
        total = {r[0] for r in c.execute("select total_steps from runs")}
    assert steps == {128, 256, 384} and total == {384}  # stage 1 (128) + PPO (256)


def _tiny(config, algo, theta=0.9, env="continuum", steps=256, **kw):
    train = {"train_steps": steps, "checkpoint_every": 128}
    knobs = {**PPO_KNOBS, "stage1_steps": 128}
    return tiny_trainer(config, env, algo, [0, 1], theta, train=train, knobs=knobs, **kw)


def _params(trainer) -> list[torch.Tensor]:
    return [p.detach().clone() for s in trainer._ppo for p in s.model.policy.parameters()]


def _snapshot(state: dict) -> dict:
    """The state as a checkpoint file holds it (the live one shares the trainer's tensors)."""
    buf = io.BytesIO()
    torch.save(state, buf)
    return torch.load(io.BytesIO(buf.getvalue()), weights_only=True)


def test_a_resumed_run_equals_an_uninterrupted_one(ppo_config):
    full = _tiny(ppo_config, "ppo-learned-shield")
    saved, rollouts = {}, []

    def keep(ck):
        buf = io.BytesIO()
        torch.save(ck.state(), buf)
        saved[ck.step] = buf.getvalue()
        rollouts.append((ck.step, ck.rollout))

    full.train(keep)
    for step in (128, 256):  # in stage 1, and mid-PPO
        resumed = _tiny(ppo_config, "ppo-learned-shield")
        resumed.load_state_dict(torch.load(io.BytesIO(saved[step]), weights_only=True))
        later = []
        resumed.train(lambda ck, later=later: later.append((ck.step, ck.rollout)))
        assert later == [r for r in rollouts if r[0] > step]
        for x, y in zip(_params(full), _params(resumed), strict=True):
            assert torch.equal(x, y)


def test_the_learned_shields_stage_one_is_two_dqns(ppo_config):
    ppo = _tiny(ppo_config, "ppo-learned-shield")
    two = _tiny(ppo_config, "two-dqn")
    boundary = {}
    ppo.train(lambda ck: boundary.setdefault(ck.step, _snapshot(ck.state())))
    two.train(lambda ck: boundary.setdefault(("two", ck.step), _snapshot(ck.state())))
    mine, theirs = boundary[128], boundary[("two", 128)]
    assert "ppo" not in mine
    _same(mine["learners"], theirs["learners"])
    _same(mine["replay"], theirs["replay"])


def _same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    else:
        assert a == b


def test_vi_shield_trains_without_unsafe_episodes_where_the_exact_mask_is_safe(ppo_config):
    """Sub Hunt's value iteration gives P_safe = 1 to some action in every state PPO visits
    here (no fallback at θ = 1): sampling only among those actions can never end unsafe,
    while plain PPO on the same seeds does."""
    gt = load_or_solve("subhunt", ppo_config.parent / "results")
    shielded, plain = [], []
    _tiny(ppo_config, "ppo-vi-shield", 1.0, "subhunt", 128, mask_source=gt).train(
        lambda ck: shielded.extend(ck.rollout)
    )
    _tiny(ppo_config, "ppo", None, "subhunt", 128).train(lambda ck: plain.extend(ck.rollout))
    assert all(r["mask_fallback_rate"] == 0.0 for r in shielded)
    assert sum(r["unsafe"] for r in shielded) == 0 and sum(r["episodes"] for r in shielded) > 0
    assert sum(r["unsafe"] for r in plain) > 0


def test_checkpoints_must_end_ppo_rollouts(ppo_config):
    with pytest.raises(ValueError, match="multiple of ppo_n_steps"):
        tiny_trainer(ppo_config, "continuum", "ppo", [0], train={"checkpoint_every": 100},
                     knobs=PPO_KNOBS)  # fmt: skip


@pytest.mark.parametrize("algo", ["ppo", "ppo-learned-shield"])
def test_the_deployed_policy_is_the_kept_policys(algo, ppo_config, tmp_path):
    theta = 0.9 if algo == "ppo-learned-shield" else None
    trainer = _tiny(ppo_config, algo, theta)
    trainer.train(lambda ck: None)
    obs = np.random.default_rng(0).uniform(-1, 1, (500, 2)).astype(np.float32)
    spec = SimpleNamespace(
        env="continuum", algo=algo, theta=theta, train=SimpleNamespace(options={}),
        config_hash="h",
    )  # fmt: skip
    for i in range(2):
        path = policies.policy_path(tmp_path, i)
        policies.save(path, policies.policy_state(trainer, i, spec, i, trainer.seeds[i]))
        kept = policies.load_policy(path)
        assert kept.masked == (theta is not None)
        assert np.array_equal(kept.act(obs), trainer.deployed_policy(i, obs, {})[0])


def test_the_learned_shield_starts_from_two_dqns_shared_stage_one(ppo_config, tmp_path):
    exp = load_experiments(ppo_config)
    db, results = f"sqlite:///{tmp_path / 's.db'}", str(tmp_path / "s")
    for algo in ("two-dqn", "ppo-learned-shield"):
        (spec,) = expand_runs(exp, ["continuum"], [algo], "tiny")
        assert run_job(Job(spec, (0,), db, results)).error is None
    with sqlite3.connect(tmp_path / "s.db") as c:
        ids = dict(c.execute("select algo, id from runs").fetchall())
        stage1 = {
            algo: c.execute(
                # wall_seconds too: rows copied from the shared file, not recomputed
                "select step, phase, goal, unsafe, return_mean, wall_seconds from metrics "
                "where run_id = ? and stage = 1 order by step, phase", (run_id,)
            ).fetchall()
            for algo, run_id in ids.items()
        }  # fmt: skip
    assert stage1["ppo-learned-shield"] == stage1["two-dqn"] and stage1["two-dqn"]


def test_a_checkpoint_interval_that_splits_a_rollout_is_bad_input(ppo_config, tmp_path):
    ppo_config.write_text(TOML.replace("checkpoint_every = 128", "checkpoint_every = 100"))
    db = tmp_path / "bad.db"
    r = _run(ppo_config, "ppo", db)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "safecli: error: continuum/ppo: checkpoint_every (100) must be a multiple of "
        "ppo_n_steps (64)"
    ]
    assert not db.exists()


def test_all_algorithms_leaves_the_ppo_methods_out():
    from safecli.cli.common import resolve_algos

    names = {a for a, _ in resolve_algos(["all"], ["continuum"])}
    assert "two-dqn" in names and not names & {"ppo", "ppo-vi-shield", "ppo-learned-shield"}
