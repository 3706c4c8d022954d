"""Running jobs: planning, the local process pool, and the progress display.

Progress is read back from the database (each run's ``step``), so the display works the
same whichever executor runs the jobs and wherever they run.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from rich.console import Console
from rich.progress import Progress

from safecli.config import RunSpec
from safecli.runner.job import Job, JobOutcome, run_job
from safecli.store import runs as store
from safecli.store.engine import Store
from safecli.store.schema import RUNNING

POLLER_WAIT_S = 2.0


def plan_jobs(
    specs: list[RunSpec],
    seeds: list[int],
    db_url: str,
    results_dir: str | Path,
    log: tuple[str, ...] = (),
) -> list[Job]:
    """One job per (domain, algorithm, θ) cell; its seeds train together, stacked."""
    return [Job(spec, tuple(seeds), db_url, str(results_dir), tuple(log)) for spec in specs]


def run_local(
    jobs: list[Job],
    *,
    workers: int,
    engine: Store,
    console: Console | None = None,
    show_progress: bool = True,
) -> list[JobOutcome]:
    """Run jobs in this process (``workers == 1``) or in a pool of processes."""
    if workers <= 1:
        return _with_progress(
            jobs, engine, console, show_progress, lambda: [run_job(j) for j in jobs]
        )

    def pool_run() -> list[JobOutcome]:
        from safecli.runner.pool import run_pool

        return run_pool(jobs, workers, engine)

    return _with_progress(jobs, engine, console, show_progress, pool_run)


def progress_columns() -> tuple:
    """The progress bar's columns: label, bar, count, elapsed, and the time remaining."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    return (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        average_rate_eta_column(),
    )


def average_rate_eta_column():
    """Time remaining at the task's average rate since it started.

    rich's own estimate uses only the last 30 s of updates; progress here arrives once per
    checkpoint, often rarer than that, so rich's column stays blank for most of a run."""
    from datetime import timedelta

    from rich.progress import TimeRemainingColumn
    from rich.text import Text

    class AverageRateETA(TimeRemainingColumn):
        def render(self, task) -> Text:
            elapsed, total = task.elapsed, task.total
            done = task.completed - task.fields.get("steps_at_start", 0)
            if task.finished or not elapsed or done <= 0 or not total:
                return super().render(task)
            left = max(0.0, elapsed * (total - task.completed) / done)
            return Text(str(timedelta(seconds=round(left))), style="progress.remaining")

    return AverageRateETA()


def without_widgets_if_missing(console: Console) -> Console:
    """In Jupyter rich draws its live display with ipywidgets, which safecli does not
    require: without it, print plain text instead (the bars as they stand at the end)."""
    if not console.is_jupyter:
        return console
    try:
        import ipywidgets  # noqa: F401
    except ImportError:
        return Console(stderr=console.stderr, force_jupyter=False, force_terminal=False)
    return console


def _with_progress(jobs, engine, console, show, body: Callable[[], list[JobOutcome]]):
    if not show:
        return body()
    console = without_widgets_if_missing(console or Console(stderr=True))
    progress = Progress(
        *progress_columns(),
        console=console,
        transient=False,
    )
    tasks = {}
    with progress:
        for job in jobs:
            total = job.spec.total_steps * len(job.seeds)
            # Not started: each clock runs from its job's first progress, not from now.
            tasks[len(tasks)] = (job, progress.add_task(job.label, total=total, start=False))
        stop = threading.Event()

        def poll() -> None:
            while not stop.wait(1.0):
                _refresh(progress, tasks, engine)

        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
        try:
            result = body()
        finally:
            stop.set()
            poller.join(POLLER_WAIT_S)  # an interrupt never waits on a slow store query
        _refresh(progress, tasks, engine)  # the final counts, after a normal end only
    return result


def _started(progress: Progress, task_id) -> bool:
    return any(t.id == task_id and t.started for t in progress.tasks)


def _refresh(progress: Progress, tasks: dict, engine: Store) -> None:
    try:
        for job, task in tasks.values():
            runs = store.runs_of(engine, job.spec.config_hash, job.seeds).values()
            steps = sum(r.step for r in runs)
            if not _started(progress, task) and any(r.status == RUNNING for r in runs):
                # The job's clock starts when a worker takes it; its ETA counts only the
                # steps done since (a resumed run starts part-way).
                progress.start_task(task)
                progress.update(task, steps_at_start=steps)
            progress.update(task, completed=steps)
    except Exception:  # the display must never break a run
        pass
