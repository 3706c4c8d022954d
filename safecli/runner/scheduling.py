"""From run specs to finished runs: seeds, the database check, the executor, the summary."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console

from safecli.config import RunSpec
from safecli.runner.executor import plan_jobs, progress_columns, run_local
from safecli.runner.job import Job
from safecli.store.engine import make_engine, mask_url, resolve_url


def seeds_for(spec: RunSpec, n_seeds: int | None, explicit: list[int] | None) -> list[int]:
    if explicit:
        return sorted(set(explicit))
    return list(range(n_seeds if n_seeds is not None else spec.train.seeds))


def plan_engine(url: str):
    """The store as a dry run reads it: None when the database does not exist or has no
    tables yet (every run is still to do), else opened without creating anything, at the
    newest schema."""
    from safecli.store import migrations
    from safecli.store.engine import StoreError, parse_url
    from safecli.store.urls import sqlite_path

    database = sqlite_path(parse_url(url))  # None: a server or an in-memory database
    if database and not Path(database).exists():
        return None
    engine = make_engine(url, create=False, check=False)
    try:
        with engine.connect() as conn:
            st = migrations.status(conn)
    except migrations.SchemaMismatch as e:
        engine.dispose()
        raise StoreError(str(e)) from None
    if st.current is None:  # a server database without tables yet
        engine.dispose()
        return None
    if st.pending:
        engine.dispose()
        raise StoreError(
            f"database schema is at revision {st.current}, this safecli needs {st.head}: "
            f"run `safecli db upgrade --db {mask_url(url)}`"
        )
    return engine


@dataclass
class RunResult:
    """What a training command did: the exit code, and per job what was trained, skipped
    or failed with the run ids and the configuration hash (``run --json``); for a dry run,
    the plan instead (`safecli.runner.estimate.plan`) and its text."""

    code: int
    jobs: list[dict] = field(default_factory=list)
    plan: dict | None = None
    plan_text: str | None = None

    def summary(self) -> dict:
        if self.plan is not None:
            return {"dry_run": True, **self.plan}
        count = lambda key: sum(len(j[key]) for j in self.jobs)  # noqa: E731
        return {
            "dry_run": False,
            "trained": count("trained_seeds"),
            "skipped": count("skipped_seeds"),
            "failed": sum(1 for j in self.jobs if j["error"]),
            "jobs": self.jobs,
        }


def solve_masks_first(planned: list[Job], engine, console: Console, show: bool) -> None:
    """Solve (and cache) the value iteration each job to run needs, here, one domain at a
    time and with a progress bar, before any job starts: parallel jobs then load the
    cache instead of each solving it silently."""
    from safecli.groundtruth import has_ground_truth, is_solved, load_or_solve
    from safecli.groundtruth.progress import reporting
    from safecli.runner.estimate import needs_vi
    from safecli.store.runs import finished_seeds

    envs = []
    for job in planned:
        env, results = job.spec.env, job.results_dir
        if not needs_vi(job.spec.algo) or env in envs or not has_ground_truth(env):
            continue
        if set(job.seeds) <= set(finished_seeds(engine, job.spec.config_hash)):
            continue
        if not is_solved(env, results):
            envs.append(env)
    for env in envs:
        if not show:
            load_or_solve(env, planned[0].results_dir)
            continue
        from rich.progress import Progress

        with Progress(*progress_columns(), console=console) as bar:
            task = bar.add_task(f"{env}: value iteration", total=None)

            def tick(_domain: str, done: int, total: int, bar=bar, task=task) -> None:
                bar.update(task, completed=done, total=total)

            with reporting(tick):
                load_or_solve(env, planned[0].results_dir)
            bar.update(task, completed=bar.tasks[0].total or 1, total=bar.tasks[0].total or 1)


def run_specs(
    specs: list[RunSpec],
    *,
    seeds_override: list[int] | None,
    n_seeds: int | None,
    db: str | None,
    results_dir: Path,
    jobs: int,
    executor: str,
    address: str | None,
    dry_run: bool,
    quiet: bool,
    with_run_ids: bool = False,
    log: tuple[str, ...] = (),
) -> RunResult:
    """Run every spec for its seeds; the result's code is the process exit code (1 if any
    job failed). Everything shown goes to stderr; the caller prints the result."""
    console = Console(stderr=True)
    url = resolve_url(db)
    # Fails here, before any work, if the store is unusable; a dry run creates nothing.
    engine = plan_engine(url) if dry_run else make_engine(url)
    if not dry_run:
        from safecli.store.dbfile import require_writable

        require_writable(engine, mask_url(url))  # before any job: one line, not one per job
    planned = []
    for spec in specs:
        seeds = seeds_for(spec, n_seeds, seeds_override)
        planned.extend(plan_jobs([spec], seeds, url, results_dir, log))
    if dry_run:
        from safecli.runner.estimate import describe_plan, plan

        result = RunResult(
            0,
            plan=plan(planned, engine, workers=jobs),
            plan_text=describe_plan(planned, engine, jobs),
        )
        if engine is not None:
            engine.dispose()
        return result
    if not quiet:
        console.print(f"[bold]safecli[/]: {len(planned)} job(s) → {mask_url(url)}")
    solve_masks_first(planned, engine, console, show=not quiet)
    if executor == "ray":
        from safecli.runner.ray_executor import run_ray

        outcomes = run_ray(
            planned, address=address, engine=engine, console=console, show_progress=not quiet
        )
    else:
        outcomes = run_local(
            planned, workers=jobs, engine=engine, console=console, show_progress=not quiet
        )
    failed = [o for o in outcomes if o.error]
    trained = sum(len(o.trained_seeds) for o in outcomes if not o.error)
    skipped = sum(len(o.skipped_seeds) for o in outcomes)
    if not quiet:
        console.print(f"trained {trained} run(s), skipped {skipped} already finished or taken")
    for o in failed:
        console.print(f"[red]failed[/]: {o.label}: {o.error}")
    rows = job_rows(planned, outcomes, engine if with_run_ids else None)
    engine.dispose()
    return RunResult(1 if failed else 0, jobs=rows)


def job_rows(planned: list[Job], outcomes: list, engine) -> list[dict]:
    """Per planned job: its cell, configuration hash, what happened, and (``engine`` given)
    the run id of each seed, read back from the store: left out (None) when the store
    cannot answer, e.g. after the failure that failed the job."""
    from safecli.store.queries import runs_frame

    by_label = {o.label: o for o in outcomes}
    df = None
    if engine is not None:
        try:
            df = runs_frame(engine)
        except Exception:  # a summary must never turn a finished command into an error
            df = None
    rows = []
    for job in planned:
        o = by_label.get(job.label)
        ids = None
        if df is not None:
            mine = df if df.empty else df[df["config_hash"] == job.spec.config_hash]
            ids = {int(r.seed): int(r.run_id) for r in mine.itertuples() if r.seed in job.seeds}
        rows.append(
            {
                "env": job.spec.env,
                "algo": job.spec.algo,
                "theta": job.spec.theta,
                "preset": job.spec.preset,
                "config_hash": job.spec.config_hash,
                "run_ids": ids,
                "trained_seeds": [] if o is None or o.error else list(o.trained_seeds),
                "skipped_seeds": [] if o is None else list(o.skipped_seeds),
                "error": None if o is None else o.error,
            }
        )
    return rows
