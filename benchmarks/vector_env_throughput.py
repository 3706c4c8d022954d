"""Steps/s of gymnasium vector envs: the batched ``vector_entry_point`` against
``SyncVectorEnv`` over single envs, under uniformly random actions (autoreset included).

    python benchmarks/vector_env_throughput.py --envs continuum subhunt --num-envs 8 64

Prints JSON lines; never asserts.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import safecli.domains  # noqa: F401  (registers the safecli/… ids)
from safecli.domains import get_domain


def steps_per_second(env, steps: int) -> float:
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, env.single_action_space.n, (steps, env.num_envs))
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps * env.num_envs / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["continuum", "subhunt", "navigation", "urban"])
    ap.add_argument("--num-envs", nargs="+", type=int, default=[8, 64])
    ap.add_argument("--steps", type=int, default=2000, help="vector steps per measurement")
    args = ap.parse_args()
    for name in args.envs:
        gym_id = get_domain(name).gym_id
        for n in args.num_envs:
            row = {"env": name, "num_envs": n, "vector_steps": args.steps}
            for mode in ("vector_entry_point", "sync"):
                env = gym.make_vec(gym_id, num_envs=n, vectorization_mode=mode)
                row[f"{mode}_steps_per_s"] = round(steps_per_second(env, args.steps))
                env.close()
            row["speedup"] = round(
                row["vector_entry_point_steps_per_s"] / row["sync_steps_per_s"], 1
            )
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
