"""From run specs to finished runs: seeds, the database check, the executor, the summary."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from safecli.algorithms import staged_algorithms
from safecli.config import RunSpec
from safecli.runner.executor import plan_jobs, run_local
from safecli.runner.job import Job, stage1_key
from safecli.store.engine import make_engine, mask_url, resolve_url


def seeds_for(spec: RunSpec, n_seeds: int | None, explicit: list[int] | None) -> list[int]:
    if explicit:
        return sorted(set(explicit))
    return list(range(n_seeds if n_seeds is not None else spec.train.seeds))


def stage1_waves(jobs: list[Job]) -> list[list[Job]]:
    """Order jobs so each Two-DQN stage 1 is trained once and reused for every θ.

    The first Two-DQN job of each stage-1 key goes in the first wave with everything else;
    the other θs of that key wait for the second wave, when the stage-1 state is on disk.
    """
    first, later, seen = [], [], set()
    for job in jobs:
        if job.spec.algo in staged_algorithms():  # Two-DQN and the deploy shield share it
            key = stage1_key(job.spec, list(job.seeds))
            if key in seen:
                later.append(job)
                continue
            seen.add(key)
        first.append(job)
    return [w for w in (first, later) if w]


def plan_engine(url: str):
    """The store as a dry run reads it: None when the database does not exist or has no
    tables yet (every run is still to do), else opened without creating anything, at the
    newest schema."""
    from sqlalchemy.engine import make_url

    from safecli.store import migrations
    from safecli.store.engine import StoreError

    parsed = make_url(url)
    database = parsed.database or ""
    on_disk = parsed.get_backend_name() == "sqlite" and database not in ("", ":memory:")
    if on_disk and not Path(database).exists():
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
) -> int:
    """Run every spec for its seeds; return the process exit code (1 if any job failed)."""
    console = Console(stderr=True)
    url = resolve_url(db)
    # Fails here, before any work, if the store is unusable; a dry run creates nothing.
    engine = plan_engine(url) if dry_run else make_engine(url)
    planned = []
    for spec in specs:
        seeds = seeds_for(spec, n_seeds, seeds_override)
        planned.extend(plan_jobs([spec], seeds, url, results_dir))
    if dry_run:
        from safecli.runner.estimate import describe_plan

        typer.echo(describe_plan(planned, engine, workers=jobs))
        if engine is not None:
            engine.dispose()
        return 0
    if not quiet:
        console.print(f"[bold]safecli[/]: {len(planned)} job(s) → {mask_url(url)}")
    outcomes = []
    for wave in stage1_waves(planned):
        if executor == "ray":
            from safecli.runner.ray_executor import run_ray

            outcomes += run_ray(
                wave, address=address, engine=engine, console=console, show_progress=not quiet
            )
        else:
            outcomes += run_local(
                wave, workers=jobs, engine=engine, console=console, show_progress=not quiet
            )
    failed = [o for o in outcomes if o.error]
    trained = sum(len(o.trained_seeds) for o in outcomes if not o.error)
    skipped = sum(len(o.skipped_seeds) for o in outcomes)
    if not quiet:
        console.print(f"trained {trained} run(s), skipped {skipped} already finished or taken")
    for o in failed:
        console.print(f"[red]failed[/]: {o.label}: {o.error}")
    engine.dispose()
    return 1 if failed else 0
