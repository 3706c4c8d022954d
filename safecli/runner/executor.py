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
from sqlalchemy import Engine

from safecli.config import RunSpec
from safecli.runner.job import Job, JobOutcome, run_job
from safecli.store import runs as store

POLLER_WAIT_S = 2.0


def plan_jobs(
    specs: list[RunSpec], seeds: list[int], db_url: str, results_dir: str | Path
) -> list[Job]:
    """One job per (domain, algorithm, θ) cell; its seeds train together, stacked."""
    return [Job(spec, tuple(seeds), db_url, str(results_dir)) for spec in specs]


def run_local(
    jobs: list[Job],
    *,
    workers: int,
    engine: Engine,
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
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
    )


def _with_progress(jobs, engine, console, show, body: Callable[[], list[JobOutcome]]):
    if not show:
        return body()
    console = console or Console(stderr=True)
    progress = Progress(
        *progress_columns(),
        console=console,
        transient=False,
    )
    tasks = {}
    with progress:
        for job in jobs:
            total = job.spec.total_steps * len(job.seeds)
            tasks[len(tasks)] = (job, progress.add_task(job.label, total=total))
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


def _refresh(progress: Progress, tasks: dict, engine: Engine) -> None:
    try:
        for job, task in tasks.values():
            steps = store.steps_done(engine, job.spec.config_hash, job.seeds)
            progress.update(task, completed=steps)
    except Exception:  # the display must never break a run
        pass
