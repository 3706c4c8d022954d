"""Where a training step's time goes: cProfile, on a CPU-time clock (fair on a loaded
machine), of `train_throughput`'s own DQN run with one torch thread. Prints the run's
rates as JSON, then the profile sorted by own time and by cumulative time.

    python benchmarks/profile_train.py [--seeds 8] [--steps 2500] [--env continuum]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import time

import torch
import train_throughput as tt

from safecli.core import numerics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="continuum")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=2500)
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--numerics", default=None, help="fast (default) or reproducible")
    args = ap.parse_args()
    numerics.apply(args.numerics)
    torch.set_num_threads(1)
    profile = cProfile.Profile(time.process_time)
    profile.enable()
    rates = tt.ours(args.env, args.steps, args.seeds)
    profile.disable()
    print(json.dumps(rates))
    for key in ("tottime", "cumulative"):
        out = io.StringIO()
        pstats.Stats(profile, stream=out).sort_stats(key).print_stats(args.top)
        print(out.getvalue())


if __name__ == "__main__":
    main()
