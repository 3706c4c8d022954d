"""``safecli run --dry-run``: what would run, and a projected wall time.

A job's time is modelled as its parts, each learned from this machine's finished jobs
(every job stores where its time went, safecli.core.timing) and falling back to the
reference machine's figures where none has run here:

* a fixed cost per job (process start, building the trainer, loading a model, database
  and checkpoint writes), by domain and algorithm;
* training: env steps × seconds per step of a stack of that many seeds, by domain,
  algorithm and network width (a stack of n seeds costs ``(c + n) / (c + m)`` of one of
  m seeds: a step's Python and small GEMMs are shared, the arithmetic is not);
* evaluation: per batched evaluation, its simulator steps (about the longest episode) and
  its episode steps, each at a per-domain rate fitted from both small checkpoint
  evaluations and large final ones;
* value iteration, once per domain whose model is not cached yet.

Training and evaluation rates are learned from each job's CPU seconds where it recorded
them (safecli.core.timing), its wall seconds otherwise: a job that shared its core with
other work does not slow the projection, which is for a machine the command has to itself.

Two-DQN's stage 1 is shared by every θ of a sweep: it is charged to the first job that
trains it and to no other (nor to any when its file already exists).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safecli.runner.job import Job
from safecli.store.queries import job_timings
from safecli.store.runs import finished_seeds

# The reference machine: a 2-core Intel Xeon @ 2.60 GHz, fast numerics, one thread per
# job, measured from the jobs of `safecli run --env all --algo all --preset quick` (commit
# 58d16c0's training code): seconds per env step of a 5-seed stack at the preset's widths
# (the quick jobs' 2-seed rates scaled by the stack model below, and by 1.13 for their
# larger share of steps before learning starts).
REFERENCE_STEP_SECONDS = {
    "subhunt": {"dqn": 2.1e-3, "two-dqn": 2.6e-3, "joint-dqn": 5.4e-3, "vi-dqn": 2.6e-3},
    "continuum": {"dqn": 1.5e-3, "two-dqn": 2.0e-3, "joint-dqn": 4.5e-3, "vi-dqn": 2.5e-3},
    "navigation": {"dqn": 5.5e-3, "two-dqn": 4.2e-3, "joint-dqn": 7.0e-3},
    "urban": {"dqn": 4.7e-3, "two-dqn": 3.9e-3, "joint-dqn": 5.4e-3, "vi-dqn": 5.2e-3},
    "highway": {"dqn": 0.25},
}
FALLBACK_STEP_SECONDS = 5e-3  # a domain neither measured nor listed above
REFERENCE_SEEDS = 5
STACK_CONSTANT = 4.0  # c in (c + n) / (c + m): fits 1, 8 and 32 stacked seeds within 2 %
# Algorithms not in the table above, as a multiple of the domain's DQN step (a second
# critic, a model lookup, Two-DQN's stage 1); PPO trains one model per seed, so its
# figure is rough.
ALGO_STEP_FACTOR = {
    "lagrangian-dqn": 1.3,
    "deploy-shield": 1.2,
    "ppo": 1.5,
    "ppo-vi-shield": 1.8,
    "ppo-learned-shield": 1.6,
}
# Per batched evaluation, by domain: seconds per simulator step (a policy call over every
# live episode) and per episode step; simulator steps of one evaluation and of a mean
# episode (the same quick jobs, least squares over each domain's jobs).
REFERENCE_EVAL = {
    "subhunt": (4.2e-4, 5.2e-6, 15.0, 11.0),
    "continuum": (4.2e-4, 1.1e-6, 92.0, 33.0),
    "navigation": (1.3e-3, 6.6e-6, 22.0, 19.0),
    "urban": (1.2e-3, 2.6e-6, 294.0, 78.0),
    "highway": (5e-2, 1e-3, 40.0, 20.0),
}
FALLBACK_EVAL = (1e-3, 5e-6, 100.0, 40.0)
REFERENCE_FIXED_SECONDS = 0.2  # per job: building the trainer, loading a model, writes
COMMAND_SECONDS = 5.0  # per command: Python, torch and the package imported, the store opened
# Seconds of a value-iteration solve on the reference machine (`safecli groundtruth ENV`,
# less the command's start), added once per domain whose jobs need a model not cached yet.
VI_SOLVE_SECONDS = {"subhunt": 6.0, "continuum": 1.0, "urban": 50.0}


def needs_vi(algo: str) -> bool:
    """Its row needs the domain's model: the mask (VI-DQN) or the exact P_safe it is scored
    on (tabular-safety)."""
    from safecli.algorithms import ALGORITHMS

    spec = ALGORITHMS.get(algo)
    return bool(spec and spec.needs_model)


def _stack(n: int) -> float:
    return STACK_CONSTANT + n


@dataclass
class Rates:
    """What this machine's finished jobs say, by domain (and algorithm, width)."""

    jobs: object  # pandas DataFrame of job_timings, possibly empty

    @classmethod
    def measured(cls, engine) -> Rates:
        import pandas as pd

        return cls.from_frame(pd.DataFrame() if engine is None else job_timings(engine))

    @classmethod
    def from_frame(cls, df) -> Rates:
        """From finished jobs' timings (`job_timings`): the usable rows, each job's fixed
        cost, and the clock its rates are read from."""
        if not df.empty:
            df = df[(df["wall_seconds"] > 0) & (df["seeds"] > 0)].copy()
            df["fixed"] = (df["wall_seconds"] - df["train_seconds"] - df["eval_seconds"]).clip(0)
            # The rates' clock: CPU seconds where the job recorded them (older jobs did not).
            for part in ("train", "eval"):
                cpu = df.get(f"{part}_cpu_seconds")
                wall = df[f"{part}_seconds"]
                df[f"{part}_time"] = wall if cpu is None else cpu.where(cpu > 0, wall)
        return cls(df)

    def _of(self, **match):
        df = self.jobs
        if getattr(df, "empty", True):
            return df
        for k, v in match.items():
            df = df[df[k].map(lambda x, v=v: x == v)]
        return df

    def step_seconds(self, env: str, algo: str, hidden: tuple, batch: int, n: int):
        """(seconds per env step of an n-seed stack, where the figure comes from)."""
        for match, what in (
            ({"env": env, "algo": algo, "hidden": hidden, "batch_size": batch}, "measured"),
            ({"env": env, "algo": algo}, "measured at another width"),
        ):
            df = self._of(**match)
            df = df[df["train_steps"] > 0] if len(df) else df
            if len(df):
                per_job = df["train_time"] / df["train_steps"] / df["seeds"].map(_stack)
                return float(per_job.median()) * _stack(n), f"{what} over {len(df)} job(s)"
        table = REFERENCE_STEP_SECONDS.get(env, {})
        dqn = table.get("dqn", FALLBACK_STEP_SECONDS)
        reference = table.get(algo, dqn * ALGO_STEP_FACTOR.get(algo, 1.0))
        return reference * _stack(n) / _stack(REFERENCE_SEEDS), "reference machine"

    def fixed_seconds(self, env: str, algo: str) -> float:
        for match in ({"env": env, "algo": algo}, {"env": env}):
            df = self._of(**match)
            if len(df):
                return float(df["fixed"].median())
        return REFERENCE_FIXED_SECONDS

    def eval_rates(self, env: str) -> tuple[float, float]:
        """(seconds per simulator step, per episode step) of a batched evaluation: the
        least-squares fit over this domain's jobs where they pin both down, else the
        reference's ratio scaled to what was measured."""
        df = self._of(env=env)
        df = df[df["eval_calls"] > 0] if len(df) else df
        ref = REFERENCE_EVAL.get(env, FALLBACK_EVAL)[:2]
        if not len(df):
            return ref
        x = df[["eval_loop_steps", "eval_episode_steps"]].to_numpy(float)
        y = df["eval_time"].to_numpy(float)
        if len(df) >= 2 and np.linalg.matrix_rank(x / x.max(axis=0)) == 2:
            coef, *_ = np.linalg.lstsq(x, y, rcond=None)
            if (coef > 0).all():
                return float(coef[0]), float(coef[1])
        scale = float(y.sum() / (x @ np.array(ref)).sum())  # one size measured: keep the ratio
        return ref[0] * scale, ref[1] * scale

    def episode_steps(self, env: str) -> tuple[float, float]:
        """(simulator steps of one evaluation, steps of a mean episode) in this domain."""
        df = self._of(env=env)
        df = df[df["eval_calls"] > 0] if len(df) else df
        if len(df) and "eval_episodes" in df and (df["eval_episodes"] > 0).all():
            loop = float((df["eval_loop_steps"] / df["eval_calls"]).median())
            mean = float((df["eval_episode_steps"] / df["eval_episodes"]).median())
            return loop, mean
        return REFERENCE_EVAL.get(env, FALLBACK_EVAL)[2:]


def _final_evaluations(spec) -> int:
    """Final evaluations per seed: the last iterate, the best checkpoint, and each again
    under the deploy rule where the preset sets one."""
    per_network = 1 + int(bool(getattr(spec.algo_settings, "deploy_rule", "")))
    return per_network * (1 + int(bool(spec.train.deploy_best)))


def _shared_stage1(job: Job) -> tuple[str | None, int]:
    """(the file of the stage 1 this job shares, its env steps), or (None, 0)."""
    from safecli.algorithms import get_algorithm

    if not get_algorithm(job.spec.algo).shares_stage1:
        return None, 0
    from safecli.config import stage1_budget
    from safecli.runner import stage1

    path = stage1.stage1_path(job.results_dir, job.spec, list(job.seeds))
    return str(path), stage1_budget(job.spec.train, job.spec.algo_settings)


def job_seconds(job: Job, todo: list[int], rates: Rates, stage1_paid: set[str]):
    """(projected seconds of ``todo``'s seeds of the job, its env steps, the step rate's
    source). Marks a shared stage 1 it pays for in ``stage1_paid``."""
    from pathlib import Path

    spec, n = job.spec, len(todo)
    if not n:
        return 0.0, 0, None
    steps = spec.total_steps
    shared, stage1_steps = _shared_stage1(job)
    if shared is not None and (shared in stage1_paid or Path(shared).exists()):
        steps -= stage1_steps  # trained once, by the job that paid for it
    elif shared is not None:
        stage1_paid.add(shared)
    train = spec.train
    per_step, source = rates.step_seconds(
        spec.env, spec.algo, tuple(train.hidden), train.batch_size, n
    )
    checkpoints = max(1, spec.total_steps // max(1, train.checkpoint_every))
    finals = _final_evaluations(spec)
    calls = n * (checkpoints + finals)
    episodes = n * (checkpoints * train.eval_episodes + finals * train.final_episodes)
    loop_steps, mean_steps = rates.episode_steps(spec.env)
    per_loop, per_episode_step = rates.eval_rates(spec.env)
    evaluation = calls * loop_steps * per_loop + episodes * mean_steps * per_episode_step
    fixed = rates.fixed_seconds(spec.env, spec.algo)
    return fixed + steps * per_step + evaluation, steps * n, source


def plan(jobs: list[Job], engine, workers: int = 1) -> dict:
    """The plan as data (``--dry-run --json``): per job the seeds to run, their env steps
    and projected seconds; the value-iteration solves still to do; totals; the rates used.
    ``engine`` None: no database yet, so every run is still to do."""
    from safecli.groundtruth import is_solved

    rates = Rates.measured(engine)
    rows, sources, solves, stage1_paid = [], {}, {}, set()
    for job in jobs:
        env = job.spec.env
        done = set() if engine is None else finished_seeds(engine, job.spec.config_hash)
        todo = [s for s in job.seeds if s not in done]
        seconds, steps, source = job_seconds(job, todo, rates, stage1_paid)
        if source is not None:
            sources[f"{env}/{job.spec.algo}"] = f"{env}/{job.spec.algo}: step rate {source}"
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
                "seconds": seconds,
            }
        )
    # Solves run first, one after another, in the command's own process, after its start.
    start = COMMAND_SECONDS if rows else 0.0
    solve_total = sum(solves.values()) + start
    total = solve_total + sum(r["seconds"] for r in rows)
    parallel = solve_total + _parallel_seconds([r["seconds"] for r in rows], workers)
    return {
        "jobs": rows,
        "vi_solves": [{"env": e, "seconds": t} for e, t in solves.items()],
        "start_seconds": start,  # the command's own start: imports, the store opened
        "runs_to_run": sum(len(r["seeds_to_run"]) for r in rows),
        "seconds_one_core": total,
        "workers": workers,
        "seconds_parallel": parallel if workers > 1 else total,
        "rates": list(sources.values()),
    }


def _parallel_seconds(seconds: list[float], workers: int) -> float:
    """The pool's makespan: each job goes to the worker that frees up first, in plan order
    (as `runner.pool` hands them out)."""
    free = [0.0] * max(1, workers)
    for s in seconds:
        free[free.index(min(free))] += s
    return max(free)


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
    lines.extend(f"  {text}" for text in p["rates"])
    return "\n".join(lines)
