"""sb3-contrib's MaskablePPO on Sub Hunt, with the value-iteration safety mask vs without.

The mask reaches MaskablePPO through `safecli.masked_env.SafetyMaskWrapper.action_masks`
only; the agent, its hyperparameters and the env are otherwise identical. For each seed:
the unsafe share of the training episodes, then a deterministic evaluation (masked where
trained masked) — unsafe % and the mean discounted return (γ of the domain, as Table 1).

    python benchmarks/maskable_ppo.py --steps 20000 --seeds 0 1 2 --theta 0.99

Prints one JSON line per (variant, seed) and a summary over seeds; never asserts.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import safecli.domains  # noqa: F401  (registers the safecli/… ids)
from safecli.domains import get_domain
from safecli.masked_env import SafetyMaskWrapper


class OutcomeLog(gym.Wrapper):
    """Records how each episode ended (goal / unsafe / timeout / started_terminal)."""

    def __init__(self, env):
        super().__init__(env)
        self.outcomes: list[str] = []

    def step(self, action):
        out = self.env.step(action)
        if out[2] or out[3]:
            self.outcomes.append(out[4].get("outcome", "timeout"))
        return out


def unsafe_pct(outcomes: list[str]) -> float:
    decided = [o for o in outcomes if o != "started_terminal"]
    return 100.0 * sum(o == "unsafe" for o in decided) / max(1, len(decided))


def make_env(masked: bool, theta: float, cache_dir: str) -> gym.Env:
    env = OutcomeLog(gym.make("safecli/SubHunt-v0"))
    return SafetyMaskWrapper.from_value_iteration(env, theta, cache_dir) if masked else env


def evaluate(model, env, masked: bool, episodes: int, seed: int, gamma: float) -> dict:
    returns, outcomes = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=10_000 * (seed + 1) + ep)
        total, disc, done = 0.0, 1.0, False
        while not done:
            masks = env.action_masks() if masked else None
            action, _ = model.predict(obs, deterministic=True, action_masks=masks)
            obs, r, term, trunc, info = env.step(int(action))
            total += disc * r
            disc *= gamma
            done = term or trunc
        returns.append(total)
        outcomes.append(info.get("outcome", "timeout"))
    return {"eval_unsafe_pct": unsafe_pct(outcomes), "eval_return": float(np.mean(returns))}


def main() -> None:
    from sb3_contrib import MaskablePPO

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="training env steps per run")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--theta", type=float, default=0.99)
    ap.add_argument("--eval-episodes", type=int, default=200)
    ap.add_argument("--cache-dir", default=None, help="VI cache (default: the default store's)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    gamma = get_domain("subhunt").gamma
    summary: dict[str, list[dict]] = {"vi-mask": [], "no-mask": []}
    for seed in args.seeds:
        for variant in summary:
            masked = variant == "vi-mask"
            env = make_env(masked, args.theta, args.cache_dir)
            t0 = time.perf_counter()
            model = MaskablePPO("MlpPolicy", env, gamma=gamma, seed=seed, device="cpu", verbose=0)
            model.learn(args.steps, use_masking=masked)
            log = env if isinstance(env, OutcomeLog) else env.env
            row = {
                "variant": variant,
                "seed": seed,
                "theta": args.theta if masked else None,
                "steps": args.steps,
                "train_episodes": len(log.outcomes),
                "train_unsafe_pct": unsafe_pct(log.outcomes),
                **evaluate(model, env, masked, args.eval_episodes, seed, gamma),
                "seconds": round(time.perf_counter() - t0, 1),
            }
            summary[variant].append(row)
            print(json.dumps(row), flush=True)
    for variant, rows in summary.items():
        out = {"variant": variant, "seeds": len(rows)}
        for key in ("train_unsafe_pct", "eval_unsafe_pct", "eval_return"):
            vals = np.array([r[key] for r in rows])
            out[key] = f"{vals.mean():.2f} ± {vals.std(ddof=1) if len(vals) > 1 else 0:.2f}"
        print(json.dumps({"summary": out}), flush=True)


if __name__ == "__main__":
    main()
