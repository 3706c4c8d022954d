"""``torch.compile`` of the TD update on a CPU: does it pay, and does it keep the numbers?

One speed lever measured: ``torch.compile`` of the update, where it pays on a CPU.
This measures it three ways, at each seed count, one torch thread:

1. ``update_us``: µs of one `QLearner.update` (TD gradient, per-seed clipping, Adam) on a
   fixed minibatch, eager against the same update with its TD gradient and clipping
   compiled (``torch.compile(fullgraph=True)``; Adam stays the eager fused kernel; compile
   time printed apart, the compiled call timed warm), and how much of the eager
   call is its batched GEMMs (torch's profiler): what no fusion of the rest can remove.
2. ``bits``: after two updates from the same state on the same minibatch, are the
   compiled learner's parameters eager's, bit for bit (and the largest difference if not)?
3. ``train``: `train_throughput.ours`' whole DQN run (Continuum World, 64-64, batch 64)
   with each learner's ``update`` swapped for its compiled twin, against eager, A/B
   interleaved (the fastest of each variant's ``--rounds``), steps per CPU second, and
   whether the trained parameters match eager's.

Inductor writes C++ for the CPU and needs a C++ compiler (``g++``); the GEMMs stay
MKL's (extern kernels), the elementwise tail around them is fused. Never asserts.

    python benchmarks/compiled_update.py [--env continuum] [--seeds 1,8,32] [--steps 3000]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import time

import numpy as np
import torch
import train_throughput as tt

from safecli.agents.learner import QLearner
from safecli.agents.networks import clip_per_model_
from safecli.agents.replay import StackedReplay
from safecli.core import numerics
from safecli.domains import get_domain


def make_learner(n: int, obs_dim: int, n_actions: int) -> QLearner:
    return QLearner(n, obs_dim, n_actions, (64, 64), lr=1e-3, init_seeds=list(range(n)))


def minibatch(n: int, obs_dim: int, n_actions: int, batch: int = 64) -> dict[str, torch.Tensor]:
    """A minibatch from a `StackedReplay` of random transitions: the strided views into
    packed rows that training's minibatches are, so the compiled graph is the one it runs."""
    rng = np.random.default_rng(0)
    replay = StackedReplay(n, 4 * batch, obs_dim, n_actions, store_mask=False)
    for _ in range(replay.capacity):
        obs, next_obs = rng.standard_normal((2, n, obs_dim))
        terminal = rng.random(n) < 0.05
        replay.add(
            obs, rng.integers(0, n_actions, n), rng.standard_normal(n), 0.0, terminal, next_obs
        )
    return replay.gather(replay.sample_indices([np.random.default_rng(i) for i in range(n)], batch))


def compiled_update(learner: QLearner):
    """``learner.update`` with its TD gradient and per-seed clipping compiled once for this
    learner (one graph, no Python fallback). Adam stays the eager fused kernel: inductor
    cannot take ``torch._fused_adam_`` on a tensor it did not make (torch 2.13 raises
    "mutating a non-functional tensor with a functional tensor"), and it is one call."""

    def clipped_gradient(batch, gamma, next_allowed, sample_weight):
        grad = learner.td_gradient(batch, gamma, next_allowed, sample_weight=sample_weight)
        clip_per_model_(grad, learner.grad_clip)
        return grad

    gradient = torch.compile(clipped_gradient, fullgraph=True, dynamic=False)

    def update(batch, gamma, next_allowed=None, sample_weight=None):
        learner.optimizer.step(gradient(batch, gamma, next_allowed, sample_weight))

    return update


def per_call_us(fn, reps: int, blocks: int = 3) -> float:
    """CPU µs per call: the fastest of ``blocks`` blocks of ``reps`` calls, after a warm-up
    block (a single block's mean moved by ±50 % between runs at one seed)."""
    for _ in range(reps):
        fn()
    best = float("inf")
    for _ in range(blocks):
        c0 = time.process_time()
        for _ in range(reps):
            fn()
        best = min(best, (time.process_time() - c0) / reps)
    return 1e6 * best


def gemm_share_us(update, reps: int = 100) -> float:
    """µs per call that ``update`` spends in its batched GEMMs (``bmm``/``baddbmm``, MKL's
    kernels), from torch's profiler: the floor no compiler of the surrounding ops removes."""
    from torch.profiler import ProfilerActivity, profile

    best = float("inf")
    for _ in range(3):  # the least of three profiled blocks, as `per_call_us` does
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(reps):
                update()
        gemm = sum(e.self_cpu_time_total for e in prof.key_averages() if e.key in GEMM_OPS)
        best = min(best, gemm / reps)
    return best


GEMM_OPS = ("aten::bmm", "aten::baddbmm")


def micro(n: int, obs_dim: int, n_actions: int, gamma: float, reps: int) -> dict:
    batch = minibatch(n, obs_dim, n_actions)
    eager, compiled = make_learner(n, obs_dim, n_actions), make_learner(n, obs_dim, n_actions)
    step = compiled_update(compiled)
    c0 = time.perf_counter()
    step(batch, gamma)  # first call: trace and compile
    compile_s = time.perf_counter() - c0
    # Bits: two updates each from equal initial states (the compile call was the first).
    eager.update(batch, gamma)
    eager.update(batch, gamma)
    step(batch, gamma)
    diff = (eager.online.flat - compiled.online.flat).abs().max().item()
    eager_us = per_call_us(lambda: eager.update(batch, gamma), reps)
    compiled_us = per_call_us(lambda: step(batch, gamma), reps)
    gemm_us = gemm_share_us(lambda: eager.update(batch, gamma))
    return {
        "seeds": n,
        "compile_seconds": round(compile_s, 1),
        "update_us_eager": round(eager_us, 1),
        "update_us_compiled": round(compiled_us, 1),
        "update_speedup": round(eager_us / compiled_us, 2),
        "update_us_in_gemms": round(gemm_us, 1),
        "gemm_us_per_seed": round(gemm_us / n, 1),
        "bits_equal_after_2_updates": diff == 0.0,
        "max_abs_param_diff": diff,
    }


def timed_first_call(update, out: list[float]):
    """``update``, with the CPU time of its first call (tracing and compiling, on the
    trainer's own first minibatch, so the graph is exactly the one training runs) written
    to ``out[0]``, for the caller to take out of the run's time."""
    first = True

    def wrapped(*args, **kwargs):
        nonlocal first
        if not first:
            return update(*args, **kwargs)
        first = False
        c0 = time.process_time()
        update(*args, **kwargs)
        out[0] = time.process_time() - c0

    return wrapped


def train_run(env: str, steps: int, n: int, compile_update: bool) -> dict:
    """`train_throughput.ours`' run, optionally with the learner's update compiled."""
    trainer = tt.dqn_trainer(env, steps, n)
    first_call = [0.0]  # CPU seconds of the first update: tracing and compiling
    if compile_update:
        trainer.q.update = timed_first_call(compiled_update(trainer.q), first_call)
    c0 = time.process_time()
    with numerics.computing():  # as a job trains: FTZ in the fast mode
        trainer.train(lambda ck: None)
    cpu = time.process_time() - c0 - first_call[0]  # compile time excluded
    digest = hashlib.sha256(trainer.q.online.flat.numpy().tobytes()).hexdigest()[:16]
    return {"steps_per_cpu_s": steps * n / cpu, "cpu_seconds": cpu, "params_sha": digest}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="continuum")
    ap.add_argument("--seeds", default="1,8,32")
    ap.add_argument("--steps", type=int, default=3000, help="training steps of each run")
    ap.add_argument("--reps", type=int, default=500, help="timed calls of the micro benchmark")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved eager/compiled pairs")
    ap.add_argument(
        "--numerics", default=None, help="fast (default) or reproducible (safecli.core.numerics)"
    )
    args = ap.parse_args()
    numerics.apply(args.numerics)  # before this process's first torch GEMM
    # Inductor writes C++ and builds it with $CXX where set, else a compiler on PATH.
    compilers = [os.environ["CXX"]] if os.environ.get("CXX") else ["g++", "c++", "clang++"]
    if not any(shutil.which(c) for c in compilers):
        print(json.dumps({"impl": "torch.compile", "skipped": f"no C++ compiler ({compilers})"}))
        return
    torch.set_num_threads(1)
    domain = get_domain(args.env)
    sim, gamma = domain.sim_cls, domain.gamma
    summary: dict = {"env": args.env, "steps": args.steps, "torch": torch.__version__}
    summary.update(numerics.provenance())
    for n in [int(x) for x in args.seeds.split(",")]:
        m = micro(n, sim.obs_dim, sim.n_actions, gamma, args.reps)
        print(json.dumps({"part": "micro", **m}), flush=True)
        runs: dict[str, list[dict]] = {"eager": [], "compiled": []}
        for _ in range(args.rounds):
            for name in runs:
                r = train_run(args.env, args.steps, n, name == "compiled")
                runs[name].append(r)
                print(json.dumps({"part": "train", "seeds": n, "variant": name, **r}), flush=True)
        best = {k: max(r["steps_per_cpu_s"] for r in v) for k, v in runs.items()}
        summary[f"seeds_{n}"] = {
            **{k: v for k, v in m.items() if k != "seeds"},
            "train_steps_per_cpu_s_eager": round(best["eager"], 1),
            "train_steps_per_cpu_s_compiled": round(best["compiled"], 1),
            "train_speedup": round(best["compiled"] / best["eager"], 2),
            "trained_params_equal": runs["eager"][0]["params_sha"]
            == runs["compiled"][0]["params_sha"],
        }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
