"""Why Penalty DQN fails on Sub Hunt at reward scale 1: an escape penalty against a kill bonus.

Sub Hunt's episodes all end in a kill (+100) or an escape, so a penalty ``P`` on escapes
and a bonus ``P`` on kills differ only by ``P·γ^T`` at the episode's end: nearly the same
objective. This trains DQN on each (and the penalty at another ``reward_scale``) with the
`benchmark` preset's Sub Hunt settings and prints, per seed, the test return and unsafe
rate, the unsafe rate during learning and the learned Q at the 80 start states (whose
true optimum is 84.43). Run from the repository root, e.g.:

    python benchmarks/penalty_sign_subhunt.py --steps 10000 \\
        "penalty=10" "bonus=10" "penalty=100" "penalty=100,reward_scale=0.01"

Each case is ``key=value`` pairs: ``penalty`` / ``bonus`` (domain reward units) and any
learner setting (`TrainSettings`, e.g. ``reward_scale``). Not a timed test.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import time

import numpy as np
import torch
from safe_methods_subhunt import train_and_score  # the sibling benchmark's loop

from safecli.agents.penalty import PenaltyDQN
from safecli.config import default_config_path, load_experiments
from safecli.domains import get_domain
from safecli.domains.base import GOAL
from safecli.domains.subhunt import start_states


class BonusDQN(PenaltyDQN):
    """The control: ``bonus`` added at a kill instead of a penalty at an escape."""

    bonus = 0.0

    def learning_reward(self, result) -> np.ndarray:
        return (result.reward + self.bonus * (result.outcome == GOAL)) * self.hp.reward_scale


def run_case(exp, case: dict, args) -> list[str]:
    domain = get_domain("subhunt")
    train = exp.train_settings("subhunt", "benchmark")
    knobs = {k: v for k, v in case.items() if k not in ("penalty", "bonus")}
    train = dataclasses.replace(train, train_steps=args.steps, checkpoint_every=args.steps, **knobs)
    algo = exp.algo_settings("subhunt", "penalty-dqn", "benchmark")
    algo = dataclasses.replace(algo, penalty=float(case.get("penalty", 0.0)))
    seeds = list(range(args.seeds))
    cls = PenaltyDQN
    if "bonus" in case:
        cls = type("Bonus", (BonusDQN,), {"bonus": float(case["bonus"])})
    trainer = cls(domain, train, algo, None, seeds)
    learn, results = train_and_score(domain, trainer, seeds, args.episodes)
    sim = domain.make_sim(80)
    sim.set_state({**sim.get_state(), **start_states()})
    obs = torch.from_numpy(sim.observe())[None].expand(len(seeds), -1, -1).contiguous()
    q = (trainer.q.values(obs) / train.reward_scale).numpy()  # in reward units
    lines = []
    for i, (seed, res) in enumerate(zip(seeds, results, strict=True)):
        best = q[i].max(-1)
        lines.append(
            f"seed {seed}: return {res['return_mean']:.1f}, unsafe test "
            f"{100 * res['unsafe'] / res['episodes']:.1f} %, learning "
            f"{100 * learn[i, 0] / learn[i, 1]:.1f} %, max_a Q(start) mean {best.mean():.1f} "
            f"[{best.min():.1f}, {best.max():.1f}]"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="+", help="key=value[,key=value…] per case")
    parser.add_argument("--steps", type=int, default=10000)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=300, help="test episodes per seed")
    args = parser.parse_args()
    torch.set_num_threads(1)
    exp = load_experiments(default_config_path())
    for text in args.cases:
        case = {k: ast.literal_eval(v) for k, v in (kv.split("=", 1) for kv in text.split(","))}
        t0 = time.perf_counter()
        lines = run_case(exp, case, args)
        print(f"{text} ({args.steps} steps, {time.perf_counter() - t0:.0f} s)", flush=True)
        for line in lines:
            print("  " + line, flush=True)


if __name__ == "__main__":
    main()
