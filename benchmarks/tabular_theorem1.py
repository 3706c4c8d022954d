"""Theorem 1 on full-size Sub Hunt: tabular Q-learning of P_safe against exact VI.

Prints one JSON line per checkpoint (transitions so far, error over visited pairs, error
over pairs visited at least 100 times, episodes and their outcomes since the previous
checkpoint) and, last, one JSON summary. The exact tables come from the ground-truth
cache (solved on first use, a few seconds).

    .venv/bin/python benchmarks/tabular_theorem1.py [--steps 100000000] [--checkpoints 12]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from safecli.agents.tabular import TabularSafetyQ, train_tabular_safety
from safecli.domains.subhunt import kill_index, n_states, start_states, state_index
from safecli.groundtruth.subhunt import load_or_solve_subhunt, peak_rss_mb


def main() -> None:
    """Run the benchmark and print its JSON lines."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000_000, help="environment transitions")
    parser.add_argument("--checkpoints", type=int, default=12, help="points on the curve")
    parser.add_argument("--n-envs", type=int, default=2048)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--omega", type=float, default=0.7, help="alpha = 1/(1+n)^omega")
    parser.add_argument("--glie-c", type=float, default=1000.0, help="eps = c/(c+N(s))")
    parser.add_argument("--size", type=int, default=20)
    parser.add_argument("--cache-dir", default="results")
    args = parser.parse_args()

    t0 = time.perf_counter()
    solution = load_or_solve_subhunt(args.cache_dir, size=args.size)
    exact = solution.p_safe_table
    load_seconds = time.perf_counter() - t0
    agent = TabularSafetyQ(
        n_states(args.size), 6, kill_index(args.size), omega=args.omega, glie_c=args.glie_c
    )
    curve: list[dict] = []
    t_train = time.perf_counter()

    def on_checkpoint(step: int, info: dict) -> None:
        row = {
            "steps": step,
            **info["error"],
            "mean_abs_min100": agent.error_vs(exact, min_visits=100)["mean_abs"],
            "episodes": info["episodes"],
            **info["outcomes"],
            "mean_return": info["mean_return"],
            "mean_safety_return": info["mean_safety_return"],
            "elapsed_s": round(time.perf_counter() - t_train, 2),
        }
        curve.append(row)
        print(json.dumps(row), flush=True)

    train_tabular_safety(
        args.steps,
        seed=args.seed,
        n_envs=args.n_envs,
        checkpoint_every=max(args.steps // args.checkpoints, args.n_envs),
        exact=exact,
        on_checkpoint=on_checkpoint,
        size=args.size,
        agent=agent,
    )
    train_seconds = time.perf_counter() - t_train
    starts = state_index(start_states(args.size), args.size)
    summary = solution.summary()
    final = agent.error_vs(exact)
    print(
        json.dumps(
            {
                "benchmark": "tabular_theorem1",
                "size": args.size,
                "steps": args.steps,
                "n_envs": args.n_envs,
                "omega": args.omega,
                "glie_c": args.glie_c,
                "train_seconds": round(train_seconds, 2),
                "transitions_per_s": round(args.steps / train_seconds),
                "final_max_abs": final["max_abs"],
                "final_mean_abs": final["mean_abs"],
                "final_mean_abs_min100": agent.error_vs(exact, min_visits=100)["mean_abs"],
                "visited_pairs": final["visited_pairs"],
                "reachable_nonterminal_pairs": 6 * summary["reachable_nonterminal_states"],
                "mean_abs_decreasing": bool(
                    np.all(np.diff([row["mean_abs"] for row in curve]) < 0)
                ),
                "learned_start_p_safe_min": float(agent.p[starts].max(axis=1).min()),
                "exact_optimal_return": summary["optimal_return"],
                "exact_solve_seconds": summary["solve_seconds"],
                "exact_load_or_solve_seconds": round(load_seconds, 2),
                "peak_rss_mb": round(peak_rss_mb(), 1),
            }
        )
    )


if __name__ == "__main__":
    main()
