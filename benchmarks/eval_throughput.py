"""Final-evaluation throughput: episodes/s of a batched evaluation per domain.

Runs ``--episodes`` episodes (default 10 000, as in the paper's Table 1) of a freshly
initialised DQN policy (one network call per step over every live episode). An untrained
policy often ends its episodes early, so each domain also gets an upper bound: the same
batch stepped for the longest possible episode (the evaluation time limit; Sub Hunt's
19 steps) with finished rows restarted, so all ``--episodes`` rows stay live and are
acted for by one network call per step throughout. Prints JSON; never asserts.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from safecli.algorithms import get_algorithm
from safecli.config import AlgoSettings, TrainSettings
from safecli.core import numerics
from safecli.domains import get_domain
from safecli.domains.base import RowRNG
from safecli.domains.registry import available_domains
from safecli.runner.evaluation import evaluate

LONGEST_EPISODE = {"subhunt": 19}  # domains with no time limit: their longest episode


def upper_bound_seconds(domain, trainer, episodes: int) -> tuple[float, int]:
    """Seconds to act and step ``episodes`` live rows for the longest episode length."""
    steps = domain.eval_max_steps or LONGEST_EPISODE[domain.name]
    sim = domain.make_sim(episodes, evaluation=True)
    rng = RowRNG(np.random.default_rng(0), episodes)
    sim.reset(rng)
    t0 = time.perf_counter()
    for _ in range(steps):
        actions, _ = trainer.deployed_policy(0, sim.observe(), sim.state)
        done = sim.step(actions, rng).done
        if done.any():
            sim.reset(rng, np.flatnonzero(done))
    return time.perf_counter() - t0, steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--envs", default="subhunt,continuum,navigation,urban")
    ap.add_argument(
        "--numerics", default=None, help="fast (default) or reproducible (safecli.core.numerics)"
    )
    args = ap.parse_args()
    numerics.apply(args.numerics)  # before this process's first torch GEMM
    torch.set_num_threads(1)
    out, bounds = {}, {}
    for env in args.envs.split(","):
        if env not in available_domains():
            continue
        domain = get_domain(env)
        hidden = (128, 128) if env == "urban" else (64, 64)
        trainer = get_algorithm("dqn").trainer_cls(
            domain, TrainSettings(hidden=hidden), AlgoSettings(), None, [0]
        )
        t0 = time.perf_counter()
        result = evaluate(
            domain,
            lambda o, s, t=trainer: t.deployed_policy(0, o, s),
            args.episodes,
            np.random.SeedSequence(0),
            gamma=domain.gamma,
        )
        dt = time.perf_counter() - t0
        bound, steps = upper_bound_seconds(domain, trainer, args.episodes)
        row = {
            "env": env,
            "episodes": args.episodes,
            "seconds": round(dt, 3),
            "episodes_per_s": round(args.episodes / dt, 1),
            "outcomes": {k: result[k] for k in ("goal", "unsafe", "timeout", "started_terminal")},
            "upper_bound_seconds": round(bound, 3),
            "upper_bound_steps": steps,
        }
        print(json.dumps(row), flush=True)
        out[env] = row["seconds"]
        bounds[env] = row["upper_bound_seconds"]
    print(json.dumps({"final_eval_seconds": out, "final_eval_upper_bound_seconds": bounds}))


if __name__ == "__main__":
    main()
