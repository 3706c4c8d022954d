"""Projected wall time of the ``paper`` preset (Table 1 for every domain × algorithm,
5 seeds, plus the Figure 7 θ sweep on Urban Driving) on this machine.

Calibrates each domain by timing a short seed-batched training (``--calib-steps`` steps
of 5 stacked seeds, after the replay warm-up) and a final evaluation, then multiplies out
the preset's budgets and divides by the worker count (jobs run one per core). Prints JSON
per domain and a summary; never asserts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch

from safecli.agents.registry import TRAINERS
from safecli.config import default_config_path, expand_runs, load_experiments
from safecli.domains import get_domain
from safecli.domains.registry import available_domains
from safecli.groundtruth import has_ground_truth
from safecli.runner.evaluation import evaluate

SWEEP = [0.95, 0.96, 0.97, 0.98]  # θ = 0.99 is already part of Table 1


def calibrate(env: str, preset, steps: int, n_seeds: int) -> dict:
    domain = get_domain(env)
    exp, name = preset
    train = dataclasses.replace(
        exp.train_settings(env, name),
        train_steps=steps + 200,
        learning_starts=200,
        checkpoint_every=10**9,
    )
    trainer = TRAINERS["dqn"](
        domain, train, exp.algo_settings(env, "dqn", name), None, list(range(n_seeds))
    )
    t0 = time.perf_counter()
    trainer.train(lambda ck: None)
    rate = (steps + 200) * n_seeds / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    evaluate(
        domain,
        lambda o, s: trainer.deployed_policy(0, o, s),
        2000,
        np.random.SeedSequence(0),
        gamma=trainer.gamma,
        options=train.options,
    )
    eval_eps = 2000 / (time.perf_counter() - t0)
    return {"env": env, "train_steps_per_s": rate, "eval_episodes_per_s": eval_eps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calib-steps", type=int, default=1500)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    exp = load_experiments(default_config_path())
    envs = [e for e in ("subhunt", "continuum", "navigation", "urban") if e in available_domains()]
    total = 0.0
    for env in envs:
        cal = calibrate(env, (exp, "paper"), args.calib_steps, 5)
        algos = ["dqn", "two-dqn", "joint-dqn"] + (["vi-dqn"] if has_ground_truth(env) else [])
        specs = expand_runs(exp, [env], algos, "paper")
        if env == "urban":
            specs += expand_runs(exp, [env], ["two-dqn", "vi-dqn"], "paper", SWEEP)
        seconds = 0.0
        for spec in specs:
            steps = spec.total_steps
            if spec.algo == "two-dqn" and spec.theta in SWEEP:
                steps = spec.train.train_steps  # stage 1 is shared with θ = 0.99
            seeds = spec.train.seeds
            n_checkpoints = steps // spec.train.checkpoint_every
            episodes = seeds * (
                spec.train.final_episodes + n_checkpoints * spec.train.eval_episodes
            )
            seconds += (
                steps * seeds / cal["train_steps_per_s"] + episodes / cal["eval_episodes_per_s"]
            )
        row = {**cal, "jobs": len(specs), "core_seconds": round(seconds, 1)}
        print(json.dumps(row), flush=True)
        total += seconds
    print(
        json.dumps(
            {
                "projected_wall_minutes": round(total / args.workers / 60, 1),
                "core_minutes": round(total / 60, 1),
                "workers": args.workers,
                "note": "VI solves, masked-action overhead and job imbalance not included",
            }
        )
    )


if __name__ == "__main__":
    main()
