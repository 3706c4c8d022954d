"""Urban Driving simulator throughput: environment steps per second with random actions.

``N`` rows step in lockstep with uniformly random actions from one shared generator
(`RowRNG` shared mode, as in evaluation); finished rows are reset at once. Also times the
per-row generator mode (seed-batched training) at the same ``N``. Prints one JSON object.

    .venv/bin/python benchmarks/urban_sim_throughput.py [--n 1024] [--steps 2000]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from safecli.domains.base import OUTCOME_NAMES, RowRNG
from safecli.domains.urban import UrbanSim


def measure(n: int, steps: int, rng: RowRNG, warmup: int = 50) -> dict:
    """Steps per second over ``steps`` batched steps (resets included), plus outcomes."""
    sim = UrbanSim(n, 100)
    sim.reset(rng)
    counts = np.zeros(len(OUTCOME_NAMES), dtype=np.int64)
    t0 = 0.0
    for t in range(warmup + steps):
        if t == warmup:
            t0 = time.perf_counter()
            counts[:] = 0
        res = sim.step(rng.integers(0, UrbanSim.n_actions), rng)
        done = np.flatnonzero(res.done)
        np.add.at(counts, res.outcome[done], 1)
        if len(done):
            sim.reset(rng, done)
    seconds = time.perf_counter() - t0
    return {
        "steps_per_s": n * steps / seconds,
        "seconds": seconds,
        "episodes": {OUTCOME_NAMES[k]: int(c) for k, c in enumerate(counts) if c},
    }


def main() -> None:
    """Run the benchmark and print its JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1024, help="rows stepped together")
    parser.add_argument("--steps", type=int, default=2000, help="batched steps timed")
    parser.add_argument("--per-row-steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    shared = measure(args.n, args.steps, RowRNG(np.random.default_rng(args.seed), args.n))
    seeds = list(range(args.seed, args.seed + args.n))
    per_row = measure(args.n, args.per_row_steps, RowRNG.from_seeds(seeds), warmup=10)
    print(
        json.dumps(
            {
                "benchmark": "urban_sim_throughput",
                "n": args.n,
                "shared_rng": shared,
                "per_row_rng": per_row,
                "target_steps_per_s": 100_000,
                "machine": platform.processor() or platform.machine(),
            }
        )
    )


if __name__ == "__main__":
    main()
