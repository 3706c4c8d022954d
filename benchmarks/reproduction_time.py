"""Projected wall time of the ``paper`` preset (Table 1 for every domain × algorithm, plus
the Figure 7 θ sweep on Urban Driving) on this machine, at the preset's seeds or ``--seeds``.

Every job of the preset is timed for real, shrunk: its trainer (the runner's own class and
settings) runs ``--fraction`` f and then 2f of every step budget (training steps, stage-1
steps, the replay warm-up), with all its seeds stacked as the runner stacks them. The two
times give a fixed cost a and a cost per full budget b (t = a + b·f); the job's projected
training time is a + b, so a fixed cost is counted once, not 1/f times. A θ-sweep
Two-DQN job reuses the θ = 0.99 job's stage 1, so only its stage 2 counts. Each
value-iteration model is solved (or loaded from ``--model-dir``) once and timed.

Evaluation is taken from ``--reference-db`` (a finished run of the preset, e.g.
reports/design/paper.db), not timed here: a shrunk job's policy is untrained, and an untrained
policy's episodes run to the time limit, so timing it would overstate evaluation many
times over. The reference's final evaluation (the time between a job's last checkpoint
row and its last final row) is scaled by seeds and counted twice over, for the checkpoint
evaluations inside training; in reports/design/paper.db it is ≤ 2 % of every job. The reference's
real job wall times are printed beside their projection at the reference's seed count.
Jobs run one per core: the projection is the list schedule of the jobs, longest first, on
``--workers``. Prints JSON per job and a summary; never asserts.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import os
import tempfile
import time
from pathlib import Path

import torch

from safecli.algorithms import get_algorithm
from safecli.config import default_config_path, expand_runs, load_experiments
from safecli.core import numerics
from safecli.domains import get_domain
from safecli.domains.registry import available_domains
from safecli.groundtruth import has_ground_truth, load_or_solve

SWEEP = [0.95, 0.96, 0.97, 0.98]  # θ = 0.99 is already part of Table 1


def shrunk(spec, fraction: float, n_seeds: int):
    """The job's settings with every step budget scaled by ``fraction``."""

    def scale(steps: int) -> int:
        return max(1, round(steps * fraction))

    train = dataclasses.replace(
        spec.train,
        train_steps=scale(spec.train.train_steps),
        learning_starts=scale(spec.train.learning_starts),
        checkpoint_every=10**9,
        seeds=n_seeds,
    )
    algo = spec.algo_settings
    if algo.stage1_steps:
        algo = dataclasses.replace(algo, stage1_steps=scale(algo.stage1_steps))
    return train, algo


def trained_seconds(spec, fraction: float, n_seeds: int, models: dict) -> float:
    """Seconds of the shrunk job's training (without the stage 1 a θ-sweep Two-DQN job
    reuses)."""
    train, algo = shrunk(spec, fraction, n_seeds)
    algorithm = get_algorithm(spec.algo)
    trainer = algorithm.trainer_cls(
        get_domain(spec.env),
        train,
        algo,
        spec.theta,
        list(range(n_seeds)),
        mask_source=models.get(spec.env) if algorithm.needs_model else None,
    )
    stage_ends: dict[int, float] = {}
    t0 = time.perf_counter()
    with numerics.computing():  # as a job trains: FTZ in the fast mode
        trainer.train(lambda ck: stage_ends.__setitem__(ck.stage, time.perf_counter() - t0))
    total = time.perf_counter() - t0
    if spec.algo == "two-dqn" and spec.theta in SWEEP:
        return total - stage_ends[1]  # stage 1 comes from the θ = 0.99 job
    return total


def projected_training(spec, fraction: float, n_seeds: int, models: dict) -> float:
    """a + b from the times at f and 2f (t = a + b·f)."""
    t1, t2 = (trained_seconds(spec, f, n_seeds, models) for f in (fraction, 2 * fraction))
    per_budget = (t2 - t1) / fraction
    return max(t1 - per_budget * fraction, 0.0) + per_budget


@dataclasses.dataclass
class ReferenceJob:
    seeds: int
    wall_seconds: float
    final_eval_seconds: float  # the final evaluation of all its seeds


def reference_jobs(db: str | None) -> dict[tuple, ReferenceJob]:
    """(env, algo, θ) → the finished job of ``db`` (one job per cell: its seeds stacked)."""
    if db is None:
        return {}
    from sqlalchemy import create_engine, text

    # Plain SQLAlchemy, read only: the reference may be at an older (readable) revision.
    with create_engine(db).connect() as c:
        rows = c.execute(
            text(
                "SELECT r.env, r.algo, r.theta, COUNT(DISTINCT r.id), MAX(r.wall_seconds), "
                "MAX(CASE WHEN m.phase = 'final' THEN m.wall_seconds END) "
                "- MAX(CASE WHEN m.phase = 'train' THEN m.wall_seconds END) "
                "FROM runs r JOIN metrics m ON m.run_id = r.id "
                "WHERE r.status = 'finished' GROUP BY r.env, r.algo, r.theta"
            )
        ).all()
    return {
        (e, a, None if t is None else round(t, 6)): ReferenceJob(n, w, max(f or 0.0, 0.0))
        for e, a, t, n, w, f in rows
    }


def list_schedule(seconds: list[float], workers: int) -> float:
    """Wall time of jobs handed, longest first, to whichever worker is free first."""
    free = [0.0] * workers
    for s in sorted(seconds, reverse=True):
        heapq.heappush(free, heapq.heappop(free) + s)
    return max(free)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, help="seeds per cell (default: the preset's)")
    ap.add_argument("--fraction", type=float, default=0.01, help="f: f and 2f are timed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reference-db", help="a finished run of the preset (evaluation times)")
    ap.add_argument("--model-dir", type=Path, help="cached value-iteration solutions")
    ap.add_argument("--envs", default="subhunt,continuum,navigation,urban", help="domains")
    ap.add_argument(
        "--numerics", default=None, help="fast (default) or reproducible (safecli.core.numerics)"
    )
    args = ap.parse_args()
    numerics.apply(args.numerics)  # before this process's first torch GEMM
    torch.set_num_threads(1)
    exp = load_experiments(default_config_path())
    reference = reference_jobs(args.reference_db)
    model_dir = args.model_dir or Path(tempfile.mkdtemp(prefix="safecli-vi-"))
    envs = [e for e in args.envs.split(",") if e in available_domains()]
    jobs, solve_seconds = [], 0.0
    for env in envs:
        algos = ["dqn", "two-dqn", "joint-dqn"] + (["vi-dqn"] if has_ground_truth(env) else [])
        specs = expand_runs(exp, [env], algos, "paper")
        if env == "urban":
            specs += expand_runs(exp, [env], ["two-dqn", "vi-dqn"], "paper", SWEEP)
        models = {}
        if has_ground_truth(env):
            t0 = time.perf_counter()
            models[env] = load_or_solve(env, model_dir)
            solve_seconds += time.perf_counter() - t0
        for spec in specs:
            n_seeds = args.seeds or spec.train.seeds
            ref = reference.get((env, spec.algo, spec.theta))
            row = {"env": env, "algo": spec.algo, "theta": spec.theta, "seeds": n_seeds}
            for n in sorted({n_seeds, ref.seeds} if ref else {n_seeds}):
                evaluation = 2 * ref.final_eval_seconds * n / ref.seeds if ref else 0.0
                projected = projected_training(spec, args.fraction, n, models) + evaluation
                row[f"projected_s_{n}_seeds"] = round(projected, 1)
            if ref:
                row[f"reference_wall_s_{ref.seeds}_seeds"] = round(ref.wall_seconds, 1)
            print(json.dumps(row), flush=True)
            jobs.append(row[f"projected_s_{n_seeds}_seeds"])
    summary = {
        "seeds_per_cell": args.seeds or "preset",
        "jobs": len(jobs),
        "core_minutes": round((sum(jobs) + solve_seconds) / 60, 1),
        "projected_wall_minutes": round(
            (list_schedule(jobs, args.workers) + solve_seconds) / 60, 1
        ),
        "vi_solve_seconds": round(solve_seconds, 1),
        "workers": args.workers,
        "fraction": args.fraction,
        "MKL_CBWR": os.environ.get("MKL_CBWR"),
        "evaluation": "from the reference database" if reference else "not included",
        "note": "list schedule, longest job first; θ-sweep Two-DQN jobs also wait for "
        "their stage 1 in the real run, which this does not model",
    }
    if reference:
        measured = [r.wall_seconds for (e, _, _), r in reference.items() if e in envs]
        summary["reference_job_wall_minutes_sum"] = round(sum(measured) / 60, 1)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
