"""Training throughput: our seed-batched DQN vs Stable-Baselines3 DQN, same run, same
machine, same domain, network, batch size, learning rate, buffer and update frequency.

Prints one JSON object per measurement and, last, a summary object with
``sb3_steps_per_s``, ``ours_1seed_steps_per_s``, ``ours_8seeds_aggregate_steps_per_s``,
``ratio_1seed`` and ``ratio_8seeds`` (ours over SB3 DQN run 8 times in sequence, whose
aggregate rate equals one run's). Both sides use one torch thread. Never asserts.

    python benchmarks/train_throughput.py [--env continuum] [--steps 20000]
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import torch

import safecli.domains  # noqa: F401  (registers the environments)
from safecli.agents.registry import TRAINERS
from safecli.config import AlgoSettings, TrainSettings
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


def ours(env: str, steps: int, n_seeds: int) -> dict:
    domain = get_domain(env)
    trainer = TRAINERS["dqn"](
        domain, settings(steps, domain.gamma), AlgoSettings(), None, list(range(n_seeds))
    )
    t0 = time.perf_counter()
    trainer.train(lambda ck: None)  # one checkpoint at the end; its callback does nothing
    dt = time.perf_counter() - t0
    return {
        "impl": "safecli",
        "seeds": n_seeds,
        "steps": steps,
        "seconds": dt,
        "aggregate_steps_per_s": steps * n_seeds / dt,
    }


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
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    dt = time.perf_counter() - t0
    return {
        "impl": "stable-baselines3",
        "seeds": 1,
        "steps": steps,
        "seconds": dt,
        "aggregate_steps_per_s": steps / dt,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="continuum")
    ap.add_argument("--steps", type=int, default=20_000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = sb3(args.env, args.steps)
    print(json.dumps(base), flush=True)
    one = ours(args.env, args.steps, 1)
    print(json.dumps(one), flush=True)
    eight = ours(args.env, args.steps, 8)
    print(json.dumps(eight), flush=True)
    sb3_rate = base["aggregate_steps_per_s"]
    print(
        json.dumps(
            {
                "env": args.env,
                "steps": args.steps,
                "sb3_steps_per_s": round(sb3_rate, 1),
                "ours_1seed_steps_per_s": round(one["aggregate_steps_per_s"], 1),
                "ours_8seeds_aggregate_steps_per_s": round(eight["aggregate_steps_per_s"], 1),
                "ratio_1seed": round(one["aggregate_steps_per_s"] / sb3_rate, 2),
                "ratio_8seeds": round(eight["aggregate_steps_per_s"] / sb3_rate, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
