"""The progress display: each job's clock starts when it does, and its ETA shows from its
first progress at the average rate since then."""

from __future__ import annotations

from rich.progress import Progress

from safecli.runner.executor import average_rate_eta_column


def _progress(clock: list[float]) -> Progress:
    return Progress(get_time=lambda: clock[0], auto_refresh=False, disable=True)


def test_eta_is_the_average_rate_since_the_task_started():
    clock = [100.0]
    progress = _progress(clock)
    task = progress.add_task("job", total=100, start=False)
    progress.start_task(task)
    progress.update(task, steps_at_start=20, completed=20)  # resumed part-way
    clock[0] = 110.0
    progress.update(task, completed=40)  # 20 steps in 10 s: 60 left take 30 s
    text = average_rate_eta_column().render(progress.tasks[0])
    assert text.plain == "0:00:30"


def test_a_task_not_started_has_no_clock():
    clock = [5.0]
    progress = _progress(clock)
    progress.add_task("waiting", total=10, start=False)
    clock[0] = 60.0
    assert progress.tasks[0].elapsed is None


def test_refresh_starts_a_jobs_clock_when_its_runs_are_taken(tmp_path):
    import json
    from types import SimpleNamespace

    from safecli.runner.executor import _refresh
    from safecli.store import runs as store
    from safecli.store.engine import make_engine

    engine = make_engine(f"sqlite:///{tmp_path / 'p.db'}")
    ids = store.register_runs(
        engine, config_hash="h", seeds=[0, 1], env="continuum", algo="dqn", theta=None,
        preset="tiny", config_json=json.dumps({}), total_steps=100, provenance={},
    )  # fmt: skip
    job = SimpleNamespace(spec=SimpleNamespace(config_hash="h"), seeds=(0, 1))
    progress = _progress([0.0])
    task = progress.add_task("job", total=200, start=False)
    _refresh(progress, {0: (job, task)}, engine)
    assert not progress.tasks[0].started
    store.claim_runs(engine, list(ids.values()), "me:1")
    _refresh(progress, {0: (job, task)}, engine)
    assert progress.tasks[0].started and progress.tasks[0].fields["steps_at_start"] == 0
