"""The dry run's time model: fixed costs apart from per-step rates, a shared stage 1
charged once, and a projection of a job close to what the same job took."""

from __future__ import annotations

import pytest

from safecli.runner import estimate
from safecli.runner.executor import plan_jobs


def _jobs(tmp_path, algo: str, thetas, preset="quick", **train):
    from safecli.config import expand_runs, load_experiments
    from tests.conftest import REPO

    exp = load_experiments(REPO / "experiments.toml")
    specs = expand_runs(exp, ["continuum"], [algo], preset, thetas)
    return [j for s in specs for j in plan_jobs([s], [0, 1], "sqlite://", tmp_path)]


def test_a_two_dqn_sweep_charges_its_shared_stage_1_once(tmp_path):
    jobs = _jobs(tmp_path, "two-dqn", [0.95, 0.97, 0.99])
    p = estimate.plan(jobs, None)
    steps = [r["env_steps"] for r in p["jobs"]]
    stage1 = jobs[0].spec.total_steps - jobs[0].spec.train.train_steps
    assert stage1 > 0
    assert steps[0] == 2 * jobs[0].spec.total_steps  # two seeds, both stages
    assert steps[1:] == [2 * (jobs[0].spec.total_steps - stage1)] * 2  # stage 2 only


def test_a_job_with_no_seed_to_run_costs_nothing(tmp_path):
    (job,) = _jobs(tmp_path, "dqn", None)
    assert estimate.job_seconds(job, [], estimate.Rates.measured(None), set())[0] == 0.0


def test_ten_times_the_steps_is_not_ten_times_the_fixed_costs(tmp_path):
    """The jump the old model made: a rate measured on a short job (mostly start-up and
    evaluation) was reused per step for a long one."""
    from dataclasses import replace

    (job,) = _jobs(tmp_path, "dqn", None)
    rates = estimate.Rates.measured(None)
    short = estimate.job_seconds(job, [0, 1], rates, set())[0]
    spec = job.spec
    long_spec = replace(spec, train=replace(spec.train, train_steps=10 * spec.train.train_steps))
    long = estimate.job_seconds(replace(job, spec=long_spec), [0, 1], rates, set())[0]
    per_step = estimate.Rates.measured(None).step_seconds(
        "continuum", "dqn", tuple(spec.train.hidden), spec.train.batch_size, 2
    )[0]
    train_part = spec.train.train_steps * per_step
    assert long - short > 8 * train_part  # the added steps, plus their checkpoints' evals
    assert long < 10 * short


def test_a_finished_job_is_projected_close_to_what_it_took(cli, tiny_config, tmp_path):
    """Measured on this machine, the same job is projected within ±30 %."""
    import json

    from safecli.store.engine import make_engine

    db = f"sqlite:///{tmp_path / 'e.db'}"
    res = cli(
        "run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--seed", "0",
        "--seed", "1", "--config", str(tiny_config), "--db", db, "-q",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    engine = make_engine(db, create=False)
    try:
        rates = estimate.Rates.measured(engine)
        (took,) = rates.jobs["wall_seconds"]
        other = tmp_path / "other.db"  # nothing finished there: every seed still to run
        plan = json.loads(
            cli(
                "run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--seed",
                "0", "--seed", "1", "--config", str(tiny_config), "--db", f"sqlite:///{other}",
                "--dry-run", "--json",
            ).stdout
        )  # fmt: skip
        assert plan["runs_to_run"] == 2
        (job,) = [
            j
            for j in _jobs_of_plan(tiny_config, tmp_path)
            if j.spec.config_hash == plan["jobs"][0]["config_hash"]
        ]
        projected = estimate.job_seconds(job, [0, 1], rates, set())[0]
    finally:
        engine.dispose()
    assert projected == pytest.approx(took, rel=0.3)


def _jobs_of_plan(config, tmp_path):
    from safecli.config import expand_runs, load_experiments

    exp = load_experiments(config)
    specs = expand_runs(exp, ["continuum"], ["dqn"], "tiny", None)
    return [j for s in specs for j in plan_jobs([s], [0, 1], "sqlite://", tmp_path)]


def _timings(**cpu) -> estimate.Rates:
    import pandas as pd

    row = {
        "env": "continuum", "algo": "dqn", "config_hash": "h", "hidden": (64, 64),
        "batch_size": 64, "seeds": 2, "wall_seconds": 100.0, "train_seconds": 80.0,
        "train_steps": 1000, "eval_seconds": 10.0, "eval_calls": 4, "eval_episodes": 400,
        "eval_loop_steps": 400, "eval_episode_steps": 8000, **cpu,
    }  # fmt: skip
    return estimate.Rates.from_frame(pd.DataFrame([row]))


def test_a_job_that_shared_its_core_projects_its_cpu_time_not_its_wall_time():
    """The rates come from CPU seconds where a job recorded them: one that got half of a
    core (wall 80 s, CPU 40 s of training) projects the 40 s a quiet machine takes."""
    loaded = _timings(train_cpu_seconds=40.0, eval_cpu_seconds=5.0)
    older = _timings()  # recorded before the CPU clock: its wall seconds stand
    args = ("continuum", "dqn", (64, 64), 64, 2)
    assert loaded.step_seconds(*args)[0] == pytest.approx(40.0 / 1000)
    assert older.step_seconds(*args)[0] == pytest.approx(80.0 / 1000)
    assert sum(loaded.eval_rates("continuum")) < sum(older.eval_rates("continuum"))
