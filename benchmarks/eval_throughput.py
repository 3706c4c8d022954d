"""Final-evaluation throughput: episodes/s of a batched evaluation per domain.

Runs ``--episodes`` episodes (default 10 000, as in the paper's Table 1) of a freshly
initialised DQN policy (one network call per step over every live episode) and, for
masked algorithms, of the same policy behind a mask. Prints JSON; never asserts.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from safecli.agents.registry import TRAINERS
from safecli.config import AlgoSettings, TrainSettings
from safecli.domains import get_domain
from safecli.domains.registry import available_domains
from safecli.runner.evaluation import evaluate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--envs", default="subhunt,continuum,navigation,urban")
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = {}
    for env in args.envs.split(","):
        if env not in available_domains():
            continue
        domain = get_domain(env)
        hidden = (128, 128) if env == "urban" else (64, 64)
        trainer = TRAINERS["dqn"](domain, TrainSettings(hidden=hidden), AlgoSettings(), None, [0])
        t0 = time.perf_counter()
        result = evaluate(
            domain,
            lambda o, s, t=trainer: t.deployed_policy(0, o, s),
            args.episodes,
            np.random.SeedSequence(0),
            gamma=domain.gamma,
        )
        dt = time.perf_counter() - t0
        row = {
            "env": env,
            "episodes": args.episodes,
            "seconds": round(dt, 3),
            "episodes_per_s": round(args.episodes / dt, 1),
            "outcomes": {k: result[k] for k in ("goal", "unsafe", "timeout", "started_terminal")},
        }
        print(json.dumps(row), flush=True)
        out[env] = row["seconds"]
    print(json.dumps({"final_eval_seconds": out}))


if __name__ == "__main__":
    main()
