"""``safecli run --dry-run``: what would run, and a projected wall time.

The rate of a domain comes from the database itself when it can: every finished run
records its job's wall time (training, checkpoint evaluations and the final evaluation),
and a job trains its seeds together, so a job's aggregate rate is the steps of its runs
over that wall time; a domain's rate is the median over its jobs. Domains with no
finished run yet fall back to fixed rates measured on the reference machine.
"""

from __future__ import annotations

from safecli.runner.job import Job
from safecli.store.queries import runs_frame
from safecli.store.runs import finished_seeds
from safecli.store.schema import FINISHED

# Aggregate env-steps/s of one seed-batched job (5 seeds, paper preset) on one core of
# the reference machine (2-core x86, CPU torch), training plus evaluations, by domain.
DEFAULT_STEPS_PER_SECOND = {
    "subhunt": 1500.0,
    "continuum": 1500.0,
    "navigation": 1100.0,
    "urban": 900.0,
    "highway": 20.0,
}
FALLBACK_STEPS_PER_SECOND = 500.0  # a domain neither measured nor listed above


def measured_rates(engine) -> dict[str, tuple[float, int]]:
    """Per domain: (median aggregate env-steps/s over finished jobs, number of jobs)."""
    df = None if engine is None else runs_frame(engine)
    if df is None or df.empty:
        return {}
    df = df[(df["status"] == FINISHED) & (df["wall_seconds"] > 0)]
    # Seeds of one configuration share a job (and its wall time).
    jobs = df.groupby(["env", "config_hash"]).agg(
        steps=("total_steps", "sum"), wall=("wall_seconds", "max")
    )
    rates = (jobs["steps"] / jobs["wall"]).groupby(level="env")
    return {env: (float(r.median()), int(r.size)) for env, r in rates}


# Seconds of a value-iteration solve on the reference machine (Sub Hunt 8.5 s and
# Continuum World 4.4 s as recorded in their caches; Urban 117 s measured under load),
# added once per domain whose VI-DQN jobs need a mask that is not cached yet.
VI_SOLVE_SECONDS = {"subhunt": 10.0, "continuum": 5.0, "urban": 120.0}


def needs_vi(algo: str) -> bool:
    """Its row needs the domain's model: the mask (VI-DQN) or the exact P_safe it is scored
    on (tabular-safety)."""
    from safecli.algorithms import ALGORITHMS

    spec = ALGORITHMS.get(algo)
    return bool(spec and spec.needs_model)


def plan(jobs: list[Job], engine, workers: int = 1) -> dict:
    """The plan as data (``--dry-run --json``): per job the seeds to run, their env steps
    and projected seconds; the value-iteration solves still to do; totals; the rates used.
    ``engine`` None: no database yet, so every run is still to do."""
    from safecli.groundtruth import is_solved

    measured = measured_rates(engine)
    rows, sources, solves = [], {}, {}
    for job in jobs:
        env = job.spec.env
        done = set() if engine is None else finished_seeds(engine, job.spec.config_hash)
        todo = [s for s in job.seeds if s not in done]
        steps = job.spec.total_steps * len(todo)
        if env in measured:
            rate, n_jobs = measured[env]
            sources[env] = f"{env}: {rate:.0f} steps/s measured over {n_jobs} job(s) here"
        else:
            rate = DEFAULT_STEPS_PER_SECOND.get(env, FALLBACK_STEPS_PER_SECOND)
            sources[env] = f"{env}: {rate:.0f} steps/s, the reference machine's (none run here)"
        needs_solve = todo and needs_vi(job.spec.algo) and env not in solves
        if needs_solve and not is_solved(env, job.results_dir):
            solves[env] = VI_SOLVE_SECONDS.get(env, 60.0)
        rows.append(
            {
                "label": job.label,
                "env": env,
                "algo": job.spec.algo,
                "theta": job.spec.theta,
                "preset": job.spec.preset,
                "config_hash": job.spec.config_hash,
                "seeds": list(job.seeds),
                "seeds_to_run": todo,
                "env_steps": steps,
                "seconds": steps / rate,
            }
        )
    # Solves run first, one after another, in the command's own process.
    solve_total = sum(solves.values())
    total = solve_total + sum(r["seconds"] for r in rows)
    longest = max((r["seconds"] for r in rows), default=0.0)
    parallel = solve_total + max(sum(r["seconds"] for r in rows) / workers, longest)
    return {
        "jobs": rows,
        "vi_solves": [{"env": e, "seconds": t} for e, t in solves.items()],
        "runs_to_run": sum(len(r["seeds_to_run"]) for r in rows),
        "seconds_one_core": total,
        "workers": workers,
        "seconds_parallel": parallel if workers > 1 else total,
        "rates": list(sources.values()),
    }


def describe_plan(jobs: list[Job], engine, workers: int = 1) -> str:
    """The plan's lines, for a person."""
    p = plan(jobs, engine, workers)
    lines = [
        f"{r['label']}: {len(r['seeds_to_run'])} to run, {r['env_steps']} env steps, "
        f"~{r['seconds'] / 60:.1f} min"
        for r in p["jobs"]
    ]
    lines += [
        f"value iteration for {s['env']} (not cached yet): ~{s['seconds'] / 60:.1f} min"
        for s in p["vi_solves"]
    ]
    lines.append(f"projected: ~{p['seconds_one_core'] / 60:.1f} min on one core")
    if workers > 1:  # a job uses one core: the longest job bounds the parallel time
        lines.append(f"  with {workers} jobs in parallel: ~{p['seconds_parallel'] / 60:.1f} min")
    lines.extend(f"  rate {text}" for text in p["rates"])
    return "\n".join(lines)
