"""Urban Driving VI safety mask: solve time and memory, then what the mask is worth.

Solves the mask afresh (``--use-cache`` loads a cached one instead) and writes it to
``<cache-dir>/groundtruth/``. Then runs ``--episodes`` evaluation episodes (400 steps)
of a driver greedy for speed — it takes the highest acceleration — once unmasked and
once restricted to the mask's allowed actions at ``--theta``, and reports both collision
rates with Wilson 95 % intervals. Prints one JSON object (run it with ``nice``).

    nice .venv/bin/python benchmarks/urban_vi.py [--resolution 2] [--episodes 10000]
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import time

import numpy as np

from safecli.core.masking import allowed_actions, fallback_fired
from safecli.domains.base import GOAL, OUTCOME_NAMES, RUNNING, UNSAFE, RowRNG
from safecli.domains.urban import UrbanSim
from safecli.groundtruth.base import cache_file, save_arrays
from safecli.groundtruth.urban import UrbanModel, load_or_solve_urban, solve_urban


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score 95 % interval of a binomial rate."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def greedy_episodes(mask, masked: bool, n: int, theta: float, seed: int, steps: int) -> dict:
    """Outcomes of ``n`` episodes of the speed-greedy driver (masked or not)."""
    sim = UrbanSim(n, steps)
    rng = RowRNG(np.random.default_rng(seed), n)
    sim.reset(rng)
    outcome = np.zeros(n, dtype=np.int8)
    length = np.zeros(n, dtype=np.int64)
    fallbacks = decisions = 0
    t0 = time.perf_counter()
    for t in range(steps):
        action = np.full(n, UrbanSim.n_actions - 1)
        if masked:
            live = outcome == RUNNING
            p = mask.p_safe(sim.state)
            allowed = allowed_actions(p, theta)
            action = UrbanSim.n_actions - 1 - allowed[:, ::-1].argmax(axis=1)
            fallbacks += int(fallback_fired(p, theta)[live].sum())
            decisions += int(live.sum())
        res = sim.step(action, rng)
        ended = (outcome == RUNNING) & (res.outcome != RUNNING)
        outcome[ended], length[ended] = res.outcome[ended], t + 1
        if (outcome != RUNNING).all():
            break
    collisions = int((outcome == UNSAFE).sum())
    lo, hi = wilson(collisions, n)
    goal = outcome == GOAL
    return {
        "episodes": n,
        "outcomes": {OUTCOME_NAMES[k]: int((outcome == k).sum()) for k in (1, 2, 3)},
        "collision_rate": collisions / n,
        "collision_rate_wilson95": [lo, hi],
        "mean_steps_to_goal": float(length[goal].mean()) if goal.any() else None,
        "fallback_share": fallbacks / decisions if decisions else None,
        "seconds": time.perf_counter() - t0,
    }


def main() -> None:
    """Run the benchmark and print its JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=float, default=2.0)
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--theta", type=float, default=0.99)
    parser.add_argument("--steps", type=int, default=400, help="evaluation time limit")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the solve")
    parser.add_argument("--cache-dir", default="results")
    parser.add_argument("--use-cache", action="store_true", help="load a cached mask if any")
    args = parser.parse_args()

    t0 = time.perf_counter()
    if args.use_cache:
        mask = load_or_solve_urban(args.cache_dir, args.resolution, threads=args.threads)
    else:
        mask = solve_urban(threads=args.threads, resolution=args.resolution)
        params = UrbanModel(resolution=args.resolution).params()
        save_arrays(cache_file(args.cache_dir, "urban", params), {"q": mask.q_table}, mask.meta)
    wall = time.perf_counter() - t0
    summary = mask.summary()

    unmasked = greedy_episodes(mask, False, args.episodes, args.theta, args.seed, args.steps)
    masked = greedy_episodes(mask, True, args.episodes, args.theta, args.seed, args.steps)
    print(
        json.dumps(
            {
                "benchmark": "urban_vi",
                "resolution": args.resolution,
                "loaded_from_cache": "loaded_from" in mask.meta,
                "states": summary["states"],
                "solve_seconds": summary["solve_seconds"],
                "solve_and_save_wall_seconds": wall,
                "sweep_equivalents": summary["sweep_equivalents"],
                "block_sweeps": summary["block_sweeps"],
                "peak_rss_mb_after_solve": summary["peak_memory_mb"],
                "peak_rss_mb_end": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                "mean_start_p_safe": summary["mean_start_p_safe"],
                "share_below_099": summary["share_below_099"],
                "theta": args.theta,
                "greedy_unmasked": unmasked,
                "greedy_masked": masked,
            }
        )
    )


if __name__ == "__main__":
    main()
