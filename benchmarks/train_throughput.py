"""Training throughput: our seed-batched DQN against two peers in the same run, on the
same machine, domain, network, batch size, learning rate, buffer and update frequency:
Stable-Baselines3's DQN and a fully compiled JAX DQN (`jax_peer.py`, the purejaxrl way;
run in a subprocess so its one-thread XLA flags apply, skipped without the `[bench]` extra).

Prints one JSON object per measurement and, last, a summary with ``sb3_steps_per_s``,
``ours_{1seed,8seeds,32seeds}...``, the JAX peer's rates, ``ratio_*`` (ours over SB3 run
N times in sequence, whose aggregate equals one run's) and ``ratio_jax_*``, plus the
arithmetic limit: the FLOPs of one seed-step over the measured batched-GEMM rate. Every
side uses one thread (``--threads N`` gives ours and SB3 N torch threads, to measure
whether one job gains from a second core; the JAX peer keeps one). Rates per CPU second
are printed beside wall-clock ones: on a loaded machine they are the fairer figure for
one-thread code. Never asserts.

    python benchmarks/train_throughput.py [--env continuum] [--steps 20000] [--seeds 1,8,32]
        [--threads 1] [--no-jax]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch

import safecli.domains  # noqa: F401  (registers the environments)
from safecli.algorithms import get_algorithm
from safecli.config import AlgoSettings, TrainSettings
from safecli.core import numerics
from safecli.domains import get_domain


def settings(steps: int, gamma: float) -> TrainSettings:
    return TrainSettings(
        hidden=(64, 64),
        lr=1e-3,
        batch_size=64,
        buffer_size=50_000,
        learning_starts=1000,
        train_freq=1,
        target_update=500,
        grad_clip=10.0,
        eps_start=1.0,
        eps_end=0.01,
        eps_fraction=0.5,
        train_steps=steps,
        checkpoint_every=10 * steps,
        gamma=gamma,
    )


def dqn_trainer(env: str, steps: int, n_seeds: int):
    """Our DQN trainer for this comparison: `settings`, seeds 0..n-1 stacked."""
    domain = get_domain(env)
    return get_algorithm("dqn").trainer_cls(
        domain, settings(steps, domain.gamma), AlgoSettings(), None, list(range(n_seeds))
    )


def ours(env: str, steps: int, n_seeds: int) -> dict:
    trainer = dqn_trainer(env, steps, n_seeds)
    t0, c0 = time.perf_counter(), time.process_time()
    with numerics.computing():  # as a job trains: FTZ in the fast mode
        trainer.train(lambda ck: None)  # one checkpoint at the end; its callback does nothing
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return _rates("safecli", n_seeds, steps, dt, cpu)


def _rates(impl: str, n_seeds: int, steps: int, dt: float, cpu: float) -> dict:
    return {
        "impl": impl,
        "seeds": n_seeds,
        "steps": steps,
        "seconds": dt,
        "cpu_seconds": cpu,
        "aggregate_steps_per_s": steps * n_seeds / dt,
        "aggregate_steps_per_cpu_s": steps * n_seeds / cpu,
    }


def flops_per_seed_step(hidden: tuple[int, ...], obs_dim: int, n_actions: int, batch: int) -> float:
    """One gradient step's multiply-adds ×2: online forward + backward (≈ 2× forward) and
    the target forward on the minibatch, plus the acting forward on one row."""
    sizes = (obs_dim, *hidden, n_actions)
    per_row = 2 * sum(a * b for a, b in zip(sizes, sizes[1:], strict=False))
    return per_row * (4 * batch + 1)


def batched_gemm_rate(n: int = 8, width: int = 64, batch: int = 64, reps: int = 2000) -> float:
    """FLOP/s of the trainer's dominant kernel: N seeds' (batch × width) @ (width × width)."""
    a, b = torch.randn(n, batch, width), torch.randn(n, width, width)
    out = torch.empty(n, batch, width)
    for _ in range(50):
        torch.bmm(a, b, out=out)
    c0 = time.process_time()
    for _ in range(reps):
        torch.bmm(a, b, out=out)
    return 2 * n * batch * width * width * reps / (time.process_time() - c0)


def jax_peer(steps: int, seeds: list[int]) -> list[dict]:
    """The compiled JAX peer's measurements, or [] where jax/optax are not installed."""
    script = Path(__file__).with_name("jax_peer.py")
    cmd = [sys.executable, str(script), "--steps", str(steps), "--seeds", ",".join(map(str, seeds))]
    try:
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    except subprocess.CalledProcessError as err:
        print(json.dumps({"impl": "jax-peer", "skipped": err.stderr.strip().splitlines()[-1:]}))
        return []
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return [r for r in rows if r.get("impl") == "jax-peer"]


def sb3(env: str, steps: int) -> dict:
    from stable_baselines3 import DQN

    domain = get_domain(env)
    s = settings(steps, domain.gamma)
    model = DQN(
        "MlpPolicy",
        gym.make(domain.gym_id),
        learning_rate=s.lr,
        buffer_size=s.buffer_size,
        learning_starts=s.learning_starts,
        batch_size=s.batch_size,
        gamma=s.gamma,
        train_freq=s.train_freq,
        gradient_steps=1,
        target_update_interval=s.target_update,
        exploration_fraction=s.eps_fraction,
        exploration_initial_eps=s.eps_start,
        exploration_final_eps=s.eps_end,
        max_grad_norm=s.grad_clip,
        policy_kwargs={"net_arch": list(s.hidden)},
        device="cpu",
        seed=0,
        verbose=0,
    )
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return _rates("stable-baselines3", 1, steps, dt, cpu)


def _key(n: int) -> str:
    return "1seed" if n == 1 else f"{n}seeds_aggregate"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="continuum")
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--seeds", default="1,8,32", help="comma list of seed counts for ours/JAX")
    ap.add_argument("--no-jax", action="store_true", help="skip the JAX peer")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for ours and SB3")
    ap.add_argument(
        "--numerics", default=None, help="fast (default) or reproducible (safecli.core.numerics)"
    )
    args = ap.parse_args()
    numerics.apply(args.numerics)  # before this process's first torch GEMM
    seed_counts = [int(x) for x in args.seeds.split(",")]
    torch.set_num_threads(args.threads)
    summary: dict = {"env": args.env, "steps": args.steps, "torch_threads": args.threads}
    # MKL's mode sets our GEMMs' (and SB3's) speed: COMPATIBLE is 2-3x slower than AUTO at
    # 8-32 seeds (benchmarks/README.md), so every summary says which one ran.
    summary.update(numerics.provenance())
    base = sb3(args.env, args.steps)
    print(json.dumps(base), flush=True)
    summary["sb3_steps_per_s"] = round(base["aggregate_steps_per_s"], 1)
    summary["sb3_steps_per_cpu_s"] = round(base["aggregate_steps_per_cpu_s"], 1)
    mine = {}
    for n in seed_counts:
        mine[n] = ours(args.env, args.steps, n)
        print(json.dumps(mine[n]), flush=True)
    peer = {} if args.no_jax else {r["seeds"]: r for r in jax_peer(args.steps, seed_counts)}
    for r in peer.values():
        print(json.dumps(r), flush=True)
    domain = get_domain(args.env)
    s = settings(args.steps, domain.gamma)
    sim = domain.sim_cls
    flops = flops_per_seed_step(s.hidden, sim.obs_dim, sim.n_actions, s.batch_size)
    gemm = batched_gemm_rate()
    summary["flops_per_seed_step"] = flops
    summary["batched_gemm_gflops"] = round(gemm / 1e9, 1)
    summary["arithmetic_limit_seed_steps_per_s"] = round(gemm / flops, 1)
    for n in seed_counts:
        k = _key(n)
        ours_rate = mine[n]["aggregate_steps_per_s"]
        summary[f"ours_{k}_steps_per_s"] = round(ours_rate, 1)
        summary[f"ours_{k}_steps_per_cpu_s"] = round(mine[n]["aggregate_steps_per_cpu_s"], 1)
        summary[f"ratio_{k.split('_')[0]}"] = round(ours_rate / base["aggregate_steps_per_s"], 2)
        summary[f"ours_{k}_share_of_arithmetic_limit"] = round(
            mine[n]["aggregate_steps_per_cpu_s"] / (gemm / flops), 3
        )
        if n in peer:
            jax_rate = peer[n]["aggregate_steps_per_s"]
            summary[f"jax_{k}_steps_per_s"] = round(jax_rate, 1)
            summary[f"jax_{k}_steps_per_cpu_s"] = round(peer[n]["aggregate_steps_per_cpu_s"], 1)
            summary[f"ratio_jax_{k.split('_')[0]}"] = round(ours_rate / jax_rate, 2)
            summary[f"ratio_jax_{k.split('_')[0]}_per_cpu_s"] = round(
                mine[n]["aggregate_steps_per_cpu_s"] / peer[n]["aggregate_steps_per_cpu_s"], 2
            )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
