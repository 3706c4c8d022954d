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


def describe_plan(jobs: list[Job], engine, workers: int = 1) -> str:
    """The plan's lines; ``engine`` None: no database yet, so every run is still to do."""
    measured = measured_rates(engine)
    lines = []
    total_seconds = longest = 0.0
    sources = {}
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
        seconds = steps / rate
        total_seconds += seconds
        longest = max(longest, seconds)
        lines.append(f"{job.label}: {len(todo)} to run, {steps} env steps, ~{seconds / 60:.1f} min")
    lines.append(f"projected: ~{total_seconds / 60:.1f} min on one core")
    if workers > 1:  # a job uses one core: the longest job bounds the parallel time
        parallel = max(total_seconds / workers, longest)
        lines.append(f"  with {workers} jobs in parallel: ~{parallel / 60:.1f} min")
    lines.extend(f"  rate {text}" for text in sources.values())
    return "\n".join(lines)
