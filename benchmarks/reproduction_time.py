"""Projected wall time of the ``paper`` preset (Table 1 for every domain × algorithm, plus
the Figure 7 θ sweep on Urban Driving) on this machine, at the preset's seeds or ``--seeds``.

Every job of the preset is timed for real, shrunk: its trainer (the runner's own class and
settings) runs ``--fraction`` of every step budget (training steps, stage-1 steps, the
replay warm-up), with all its seeds stacked as the runner stacks them; the time over the
fraction is the job's projected training time. A θ-sweep Two-DQN job reuses the θ = 0.99
job's stage 1, so only its stage 2 counts. Evaluation (every checkpoint's and the final
10 000 episodes per seed) is projected from a timed 2 000-episode evaluation per domain,
and each value-iteration model is solved (or loaded) once and timed. Jobs run one per
core: the projection is the list schedule of the jobs, longest first, on ``--workers``.

``--reference-db`` (a database of the same preset, e.g. reports/paper.db) prints each
job's real wall time there beside its projection at that database's seed count, so the
shrinking can be checked against a real run. Prints JSON per job and a summary; never
asserts.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from safecli.algorithms import get_algorithm
from safecli.config import default_config_path, expand_runs, load_experiments
from safecli.domains import get_domain
from safecli.domains.registry import available_domains
from safecli.groundtruth import has_ground_truth, load_or_solve
from safecli.runner.evaluation import evaluate

SWEEP = [0.95, 0.96, 0.97, 0.98]  # θ = 0.99 is already part of Table 1
EVAL_CALIBRATION_EPISODES = 2000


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


def time_training(spec, fraction: float, n_seeds: int, models: dict) -> dict:
    """Seconds of the shrunk job's training, all stages and of stage 1 alone."""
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
    trainer.train(lambda ck: stage_ends.__setitem__(ck.stage, time.perf_counter() - t0))
    total = time.perf_counter() - t0
    return {"total": total, "stage1": stage_ends.get(1, 0.0) if algorithm.shares_stage1 else 0.0}


def eval_rate(env: str, spec) -> float:
    """Episodes per second of a batched evaluation of an untrained DQN on ``env``."""
    train, algo = shrunk(spec, 0.0, 1)
    trainer = get_algorithm("dqn").trainer_cls(get_domain(env), train, algo, None, [0])
    t0 = time.perf_counter()
    evaluate(
        get_domain(env),
        lambda o, s: trainer.deployed_policy(0, o, s),
        EVAL_CALIBRATION_EPISODES,
        np.random.SeedSequence(0),
        gamma=trainer.gamma,
        options=train.options,
    )
    return EVAL_CALIBRATION_EPISODES / (time.perf_counter() - t0)


def reference_walls(db: str | None) -> dict:
    """(env, algo, θ) → (seeds, job wall seconds) of the finished runs of ``db``."""
    if db is None:
        return {}
    from sqlalchemy import create_engine, text

    # Plain SQLAlchemy, read only: the reference may be at an older (readable) revision.
    with create_engine(db).connect() as c:
        rows = c.execute(
            text(
                "SELECT env, algo, theta, COUNT(*), MAX(wall_seconds) FROM runs "
                "WHERE status = 'finished' GROUP BY env, algo, theta"
            )
        ).all()
    return {(e, a, None if t is None else round(t, 6)): (n, w) for e, a, t, n, w in rows}


def list_schedule(seconds: list[float], workers: int) -> float:
    """Wall time of jobs handed, longest first, to whichever worker is free first."""
    free = [0.0] * workers
    for s in sorted(seconds, reverse=True):
        heapq.heappush(free, heapq.heappop(free) + s)
    return max(free)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, help="seeds per cell (default: the preset's)")
    ap.add_argument("--fraction", type=float, default=0.02, help="share of each budget timed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reference-db", help="a finished run of the preset to compare with")
    ap.add_argument("--model-dir", type=Path, help="cached value-iteration solutions")
    ap.add_argument("--envs", default="subhunt,continuum,navigation,urban", help="domains")
    args = ap.parse_args()
    torch.set_num_threads(1)
    exp = load_experiments(default_config_path())
    reference = reference_walls(args.reference_db)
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
        per_eval_episode = 1.0 / eval_rate(env, specs[0])
        for spec in specs:
            n_seeds = args.seeds or spec.train.seeds
            ref = reference.get((env, spec.algo, spec.theta))
            sizes = sorted({n_seeds, ref[0]} if ref else {n_seeds})
            row = {"env": env, "algo": spec.algo, "theta": spec.theta, "seeds": n_seeds}
            for n in sizes:
                timed = time_training(spec, args.fraction, n, models)
                trained = timed["total"]
                if spec.algo == "two-dqn" and spec.theta in SWEEP:
                    trained -= timed["stage1"]  # stage 1 comes from the θ = 0.99 job
                checkpoints = spec.total_steps // spec.train.checkpoint_every
                episodes = n * (spec.train.final_episodes + checkpoints * spec.train.eval_episodes)
                projected = trained / args.fraction + episodes * per_eval_episode
                row[f"projected_s_{n}_seeds"] = round(projected, 1)
            if ref:
                row[f"reference_wall_s_{ref[0]}_seeds"] = round(ref[1], 1)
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
        "note": "list schedule, longest job first; θ-sweep Two-DQN jobs also wait for "
        "their stage 1 in the real run, which this does not model",
    }
    if reference:
        summary["reference_job_wall_minutes_sum"] = round(
            sum(w for _, w in reference.values()) / 60, 1
        )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
