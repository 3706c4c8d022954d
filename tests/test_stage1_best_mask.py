"""Two-DQN's mask from its best stage-1 checkpoint (`stage1_best_mask`): selection on the
goal rate of stage 1's checkpoint evaluations (a later one wins ties, stage 2 never
counts), the weights put in place at the boundary only where the best is not the last,
resumable state, and a job whose best stage-1 checkpoints are its last is bit-for-bit
the job without the switch."""

import dataclasses
import json

import pandas as pd
import torch

from safecli.config import expand_runs, load_experiments
from safecli.runner.best import BestStage1Mask, stage1_mask_tracker
from safecli.runner.job import Job, run_job
from safecli.runner.policies import policy_path
from safecli.store.engine import make_engine
from tests.tiny_runs import tiny_trainer


def _trainer(tiny_config, algo):
    return tiny_trainer(tiny_config, "continuum", algo, [0, 1], 0.9)


def _result(goal, episodes=10):
    return {"goal": goal, "episodes": episodes}


def test_selection_restore_and_state(tiny_config):
    trainer = _trainer(tiny_config, "two-dqn")
    assert stage1_mask_tracker(trainer, False) is None
    assert stage1_mask_tracker(_trainer(tiny_config, "dqn"), True) is None  # no stage 1
    best = stage1_mask_tracker(trainer, True)
    p = trainer.p.online.flat
    snapshots = {}
    # seed 0: best at 300 (tied at 400 is later, so 400), last at 400 -> untouched;
    # seed 1: best at 200, worse later -> restored
    for step, goals in [(200, (5, 9)), (300, (8, 4)), (400, (8, 7))]:
        p.add_(1.0)
        snapshots[step] = p.clone()
        for i in range(2):
            best.observe(i, step, 1, _result(goals[i]))
    best.observe(1, 600, 2, _result(10))  # stage 2 never counts
    assert best.steps == [400, 200] and best.goal_rates == [0.8, 0.9]
    again = BestStage1Mask(trainer)
    again.load_state_dict(best.state_dict())
    assert again.steps == [400, 200] and torch.equal(again.params["p"], best.params["p"])
    before = p.clone()
    assert best.restore(400) == [400, 200]
    assert torch.equal(p[0], before[0])  # the last checkpoint was the best: not touched
    assert torch.equal(p[1], snapshots[200][1])
    assert not torch.equal(trainer.p.target.flat[1], p[1])  # the target is left alone


def _metrics(db):
    engine = make_engine(db)
    df = pd.read_sql(
        "select run_id, phase, step, stage, goal, unsafe, return_mean, extra_json "
        "from metrics order by run_id, phase, step",
        engine,
    )
    engine.dispose()
    return df


def test_job_records_the_mask_step_and_matches_the_plain_run_where_the_last_is_best(
    tiny_config, tmp_path
):
    exp = load_experiments(tiny_config)
    (spec,) = expand_runs(exp, ["continuum"], ["two-dqn"], "tiny")
    settings = dataclasses.replace(spec.algo_settings, stage1_best_mask=True)
    switched = dataclasses.replace(spec, algo_settings=settings)
    assert switched.config_hash != spec.config_hash
    out = {}
    for name, s in (("plain", spec), ("best", switched)):
        db = f"sqlite:///{tmp_path}/{name}.db"
        assert run_job(Job(s, (0, 1), db, str(tmp_path / name))).error is None
        out[name] = _metrics(db)
    plain, best = out["plain"], out["best"]
    stage1 = best[(best["stage"] == 1) & (best["phase"] == "train")]
    boundary = stage1[stage1["step"] == stage1["step"].max()]
    chosen = [json.loads(x)["stage2_mask_from_step"] for x in boundary["extra_json"]]
    for run_id, step in zip(boundary["run_id"], chosen, strict=True):
        rows = stage1[stage1["run_id"] == run_id]
        rate = rows["goal"] / 10
        expected = rows["step"][rate == rate.max()].max()  # the later of a tie
        assert step == expected
    cols = ["phase", "step", "goal", "unsafe", "return_mean"]
    same_stage1 = (plain["stage"] == 1).to_numpy()
    pd.testing.assert_frame_equal(  # stage 1 itself is untouched by the switch
        plain[same_stage1][cols].reset_index(drop=True),
        best[(best["stage"] == 1).to_numpy()][cols].reset_index(drop=True),
    )
    last = int(boundary["step"].iloc[0])
    assert last in chosen and min(chosen) < last  # this budget exercises both paths
    for run_id, step in zip(boundary["run_id"], chosen, strict=True):
        p_mine, p_theirs = (_kept_p_safe(tmp_path / n, run_id) for n in ("best", "plain"))
        if step == last:  # its mask is stage 1's last iterate, as without the switch
            assert torch.equal(p_mine, p_theirs)
            mine = best[best["run_id"] == run_id][cols].reset_index(drop=True)
            theirs = plain[plain["run_id"] == run_id][cols].reset_index(drop=True)
            pd.testing.assert_frame_equal(mine, theirs)
        else:  # an earlier P_safe masks stage 2 and is the kept policy's
            assert not torch.equal(p_mine, p_theirs)


def _kept_p_safe(results_dir, run_id):
    kept = torch.load(policy_path(results_dir, run_id), weights_only=True)
    return kept["p_safe"]["flat"]


class _Killed(Exception):
    pass


def test_a_run_killed_at_the_boundary_resumes_to_the_same_mask(tiny_config, tmp_path, monkeypatch):
    import safecli.runner.job as job_module

    exp = load_experiments(tiny_config)
    (spec,) = expand_runs(exp, ["continuum"], ["two-dqn"], "tiny")
    settings = dataclasses.replace(spec.algo_settings, stage1_best_mask=True)
    spec = dataclasses.replace(spec, algo_settings=settings)
    whole = f"sqlite:///{tmp_path}/whole.db"
    assert run_job(Job(spec, (0, 1), whole, str(tmp_path / "whole"))).error is None

    evaluate, calls = job_module.evaluate, []

    def dies_at_the_boundary(*args, **kwargs):  # the 3rd checkpoint evaluation: step 400
        calls.append(1)
        if len(calls) == 3:
            raise _Killed("killed at the stage boundary")
        return evaluate(*args, **kwargs)

    db = f"sqlite:///{tmp_path}/resumed.db"
    monkeypatch.setattr(job_module, "evaluate", dies_at_the_boundary)
    assert run_job(Job(spec, (0, 1), db, str(tmp_path / "resumed"))).error is not None
    later = []

    def counted(*args, **kwargs):
        later.append(1)
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(job_module, "evaluate", counted)
    assert run_job(Job(spec, (0, 1), db, str(tmp_path / "resumed"))).error is None
    assert len(later) == 8 + 2  # resumed after step 200: 4 checkpoints × 2 seeds, 2 finals
    cols = ["run_id", "phase", "step", "goal", "unsafe", "return_mean", "extra_json"]
    pd.testing.assert_frame_equal(_metrics(whole)[cols], _metrics(db)[cols])
    for run_id in (1, 2):
        assert torch.equal(
            _kept_p_safe(tmp_path / "whole", run_id), _kept_p_safe(tmp_path / "resumed", run_id)
        )
