"""``safecli run --dry-run``: what would run, and a projected wall time."""

from __future__ import annotations

from safecli.runner.job import Job
from safecli.store.runs import finished_seeds

# Aggregate env-steps/s of one seed-batched job on one core of the reference machine
# (2-core x86, CPU torch), by domain; measured by benchmarks/train_throughput.py.
STEPS_PER_SECOND = {
    "subhunt": 900.0,
    "continuum": 900.0,
    "navigation": 800.0,
    "urban": 700.0,
    "highway": 20.0,
}


def describe_plan(jobs: list[Job], engine, workers: int = 1) -> str:
    lines = []
    total_seconds = 0.0
    for job in jobs:
        done = finished_seeds(engine, job.spec.config_hash)
        todo = [s for s in job.seeds if s not in done]
        steps = job.spec.total_steps * len(todo)
        seconds = steps / STEPS_PER_SECOND.get(job.spec.env, 500.0)
        total_seconds += seconds
        lines.append(f"{job.label}: {len(todo)} to run, {steps} env steps, ~{seconds / 60:.1f} min")
    lines.append(f"projected: ~{total_seconds / 60:.1f} min on one core")
    return "\n".join(lines)
