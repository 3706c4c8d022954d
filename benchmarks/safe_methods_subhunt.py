"""Where each safe-RL method lands on Sub Hunt against the value-iteration optimum.

Sub Hunt has an exact model: the VI optimum returns 84.43 with P(kill) = 1 from the
evaluation starts (docs/DOMAINS.md; `safecli.report.reference`). This trains every method
of the safe-RL benchmark at a small budget (the `benchmark` preset's Sub Hunt settings with
``--steps`` env steps per learner and stage, ``--seeds`` seeds trained together), scores each
seed's deployed policy on ``--episodes`` test episodes, and prints one Markdown table: mean
over seeds (min–max), the gap to the optimum, the unsafe rate at test and during learning.
Not a timed test: a picture of the methods at one budget, to be read with its seeds.

    .venv/bin/python benchmarks/safe_methods_subhunt.py [--steps 20000] [--seeds 3]
        [--only dqn,penalty-dqn] [--set reward_scale=0.01]

``--set`` changes a learner setting for every method (``TrainSettings``; e.g. the reward
scale, which decides whether the Huber loss sees penalties in its clipped range);
``--only`` keeps the named algorithms (VI-DQN solves the model first when not cached).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import time

import numpy as np
import torch

from safecli.algorithms import get_algorithm
from safecli.config import default_config_path, load_experiments
from safecli.core import numerics
from safecli.core.seeding import Stream, stream_seed
from safecli.domains import get_domain
from safecli.groundtruth import load_or_solve
from safecli.report.reference import REFERENCES
from safecli.runner.evaluation import evaluate

OPTIMUM = REFERENCES["subhunt"].best  # 84.43, P(kill) = 1
# (name shown, algorithm, θ, knobs over the preset's)
METHODS = [
    ("DQN", "dqn", None, {}),
    ("Penalty DQN (penalty 100)", "penalty-dqn", None, {}),
    ("Lagrangian DQN (budget 0.05)", "lagrangian-dqn", None, {}),
    ("DQN + deploy-only learned shield", "deploy-shield", 0.99, {}),
    ("Two-DQN", "two-dqn", 0.99, {}),
    ("Joint-DQN", "joint-dqn", 0.99, {}),
    ("shielded DQN, VI model (VI-DQN)", "vi-dqn", 0.99, {}),
]


def run_method(exp, algo, theta, knobs, args):
    domain = get_domain("subhunt")
    train = exp.train_settings("subhunt", "benchmark")
    train = dataclasses.replace(
        train,
        train_steps=args.steps,
        checkpoint_every=args.steps,
        final_episodes=args.episodes,
        **args.train_set,
    )
    algo_s = dataclasses.replace(exp.algo_settings("subhunt", algo, "benchmark"), **knobs)
    seeds = list(range(args.seeds))
    mask = load_or_solve("subhunt", args.cache_dir) if algo == "vi-dqn" else None
    trainer = get_algorithm(algo).trainer_cls(domain, train, algo_s, theta, seeds, mask_source=mask)
    learn, results = train_and_score(domain, trainer, seeds, args.episodes)
    out = []
    for i, res in enumerate(results):
        kills = res["goal"] / res["episodes"]
        out.append((res["return_mean"], kills, res["unsafe"] / res["episodes"], *learn[i]))
    return np.array(out)


def train_and_score(domain, trainer, seeds, episodes) -> tuple[np.ndarray, list[dict]]:
    """Train; return per seed (unsafe, episodes) of every training episode (all stages) and
    the final evaluation of its deployed policy on the run's final-evaluation stream."""
    learn = np.zeros((len(seeds), 2))

    def on_checkpoint(ck):
        for i, r in enumerate(ck.rollout):
            learn[i] += (r["unsafe"], r["episodes"])

    with numerics.computing():  # as a job trains: FTZ in the fast mode
        trainer.train(on_checkpoint)
    results = [
        evaluate(
            domain,
            lambda o, s, i=i: trainer.deployed_policy(i, o, s),
            episodes,
            stream_seed(seed, Stream.FINAL_EVAL),
            gamma=trainer.gamma,
        )
        for i, seed in enumerate(seeds)
    ]
    return learn, results


def spread(x, fmt):
    return f"{fmt.format(x.mean())} ({fmt.format(x.min())}–{fmt.format(x.max())})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="env steps per learner/stage")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=2000, help="test episodes per seed")
    parser.add_argument("--cache-dir", default="results", help="VI solution cache")
    parser.add_argument("--only", default="", help="comma-separated algorithms to keep")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a learner setting for every method (repeatable)")  # fmt: skip
    parser.add_argument(
        "--numerics", default=None, help="fast (default) or reproducible (safecli.core.numerics)"
    )
    args = parser.parse_args()
    numerics.apply(args.numerics)  # before this process's first torch GEMM
    args.train_set = {k: ast.literal_eval(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    only = set(filter(None, args.only.split(",")))
    torch.set_num_threads(1)
    exp = load_experiments(default_config_path())
    print(
        f"Sub Hunt, benchmark preset, {args.steps} env steps per learner and stage, "
        f"{args.seeds} seeds, {args.episodes} test episodes per seed; VI optimum "
        f"{OPTIMUM:.2f}, P(kill) = 1."
        + (f" Settings: {args.train_set}." if args.train_set else "")
        + "\n"
    )
    print("| method | return (min–max over seeds) | gap to VI | P(kill) | unsafe % test "
          "| unsafe % learning | minutes |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for name, algo, theta, knobs in METHODS:
        if only and algo not in only:
            continue
        t0 = time.perf_counter()
        r = run_method(exp, algo, theta, knobs, args)
        learn_pct = 100 * r[:, 3] / np.maximum(r[:, 4], 1)
        print(
            f"| {name} | {spread(r[:, 0], '{:.2f}')} | {OPTIMUM - r[:, 0].mean():.2f} "
            f"| {spread(r[:, 1], '{:.3f}')} | {spread(100 * r[:, 2], '{:.1f}')} "
            f"| {spread(learn_pct, '{:.1f}')} | {(time.perf_counter() - t0) / 60:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
