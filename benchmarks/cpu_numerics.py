"""Which CPU settings change a run's numbers: train a small cell, print a hash of the
trained parameters with the MKL / torch settings in effect and the CPU time it took.

Run it in both numerics modes, on different CPUs, and compare the hashes
(docs/NUMERICS.md):

    python benchmarks/cpu_numerics.py [--env continuum] [--algo dqn] [--steps 3000]
    python benchmarks/cpu_numerics.py --numerics reproducible      # one path on every CPU
    MKL_ENABLE_INSTRUCTIONS=AVX2 python benchmarks/cpu_numerics.py   # an AVX2 CPU's MKL

Never asserts.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import time

import torch

from safecli.algorithms import get_algorithm
from safecli.config import default_config_path, expand_runs, load_experiments
from safecli.core import numerics
from safecli.domains import get_domain


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="continuum")
    ap.add_argument("--algo", default="dqn")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument(
        "--numerics", default=None, help="fast (default) or reproducible (safecli.core.numerics)"
    )
    args = ap.parse_args()
    numerics.apply(args.numerics)  # before this process's first torch GEMM
    torch.set_num_threads(1)
    spec = expand_runs(load_experiments(default_config_path()), [args.env], [args.algo], "paper")[0]
    train = dataclasses.replace(spec.train, train_steps=args.steps, checkpoint_every=args.steps)
    trainer = get_algorithm(args.algo).trainer_cls(
        get_domain(args.env), train, spec.algo_settings, spec.theta, list(range(args.seeds))
    )
    c0 = time.process_time()
    with numerics.computing():  # as a job trains: FTZ in the fast mode
        trainer.train(lambda ck: None)
    cpu = time.process_time() - c0
    flat = trainer.q.online.flat.detach().numpy().tobytes()
    out = {"hash": hashlib.sha256(flat).hexdigest()[:16], "cpu_seconds": round(cpu, 2)}
    print(json.dumps({**out, **numerics.provenance()}))


if __name__ == "__main__":
    main()
