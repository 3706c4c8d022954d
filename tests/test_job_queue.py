"""When each planned job may start: at once, except a job that reuses another's Two-DQN
stage 1, which waits for that stage 1 to be saved — not for every other job to end."""

from __future__ import annotations

import sqlite3
from datetime import datetime
from pathlib import Path

from safecli.config import expand_runs, load_experiments
from safecli.runner.executor import plan_jobs
from safecli.runner.job_queue import JobQueue, stage1_leaders
from safecli.runner.stage1 import stage1_path
from tests.conftest import TINY_TOML, run_cli


def _plan(tmp_path: Path, algos: list[str], thetas: list[float]):
    cfg = tmp_path / "experiments.toml"
    cfg.write_text(TINY_TOML)
    specs = expand_runs(load_experiments(cfg), ["continuum"], algos, "tiny", thetas)
    return plan_jobs(specs, [0, 1], f"sqlite:///{tmp_path / 'r.db'}", tmp_path / "res")


def _popped(queue: JobQueue) -> list[int]:
    out = []
    while (item := queue.pop_ready()) is not None:
        out.append(item[0])
    return out


def test_only_jobs_sharing_a_stage1_wait_and_they_wait_for_its_leader(tmp_path):
    jobs = _plan(tmp_path, ["two-dqn", "dqn", "deploy-shield"], [0.9, 0.95])
    names = [(j.spec.algo, j.spec.theta) for j in jobs]
    leader = names.index(("two-dqn", 0.9))
    followers = {i for i, (a, t) in enumerate(names) if a != "dqn" and i != leader}
    assert stage1_leaders(jobs) == dict.fromkeys(followers, leader)

    queue = JobQueue(jobs)
    first = _popped(queue)
    assert set(first) == set(range(len(jobs))) - followers  # DQN does not wait
    assert queue  # the followers are still pending
    queue.ended(leader)
    assert set(_popped(queue)) == followers and not queue


def test_a_follower_starts_as_soon_as_the_stage1_file_is_saved(tmp_path):
    jobs = _plan(tmp_path, ["two-dqn"], [0.9, 0.95])
    queue = JobQueue(jobs)
    assert _popped(queue) == [0]
    assert queue.pop_ready() is None  # stage 1 still training
    path = stage1_path(jobs[1].results_dir, jobs[1].spec, list(jobs[1].seeds))
    path.parent.mkdir(parents=True)
    path.write_bytes(b"")  # what the leader saves at the end of its stage 1
    assert _popped(queue) == [1] and not queue


def test_a_pool_of_two_runs_the_second_theta_beside_the_first_ones_stage2(tmp_path):
    """Two θs of one Two-DQN and two workers: the second θ starts once stage 1 is saved,
    while the first θ's (longer) stage 2 still runs, and reuses that stage 1."""
    cfg = tmp_path / "experiments.toml"
    cfg.write_text(
        TINY_TOML.replace("train_steps = 600", "train_steps = 8000").replace(
            "checkpoint_every = 200", "checkpoint_every = 2000"
        )
    )
    db = tmp_path / "r.db"
    out = run_cli(
        "run", "--env", "continuum", "--algo", "two-dqn", "--theta", "0.9,0.95",
        "--preset", "tiny", "--config", str(cfg), "--db", f"sqlite:///{db}", "--seeds", "1",
        "--jobs", "2", "-q",
        env={"SAFECLI_RESULTS": str(tmp_path / "res")},
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    con = sqlite3.connect(db)
    rows = con.execute("select theta, started_at, finished_at, id from runs").fetchall()
    (_, start_a, end_a, id_a), (_, start_b, end_b, id_b) = sorted(rows)
    assert datetime.fromisoformat(start_b) < datetime.fromisoformat(end_a)  # no barrier
    stage1 = "select step, goal, unsafe, return_mean from metrics where run_id = ? and stage = 1"
    a, b = (con.execute(stage1 + " order by step", (i,)).fetchall() for i in (id_a, id_b))
    assert a and a == b  # the second θ started from the first one's stage 1
