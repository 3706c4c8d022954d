"""Safety during learning: the unsafe share of every real training episode (phase
``rollout``, Two-DQN's stage 1 included) — or, with ``--phase train``, of the frozen-policy
checkpoint evaluations — per domain × algorithm (for REPRODUCTION.md).

Per seed: unsafe episodes / episodes not started in a terminal region, over the whole
training. Shown: mean over seeds of the per-seed rates [95 % Student-t interval over seeds, clipped
to [0, 100]; "n < 3" below 3 seeds], and the rate pooled over seeds with its 95 % Wilson interval.

    python scripts/rollout_safety.py sqlite:///reports/design/paper.db [--theta 0.99] \
        [--phase train]
"""

from __future__ import annotations

import argparse

from safecli.report.select import latest_config
from safecli.report.stats import TOO_FEW, mean_ci, wilson_interval
from safecli.store.engine import make_engine
from safecli.store.queries import metrics_frame


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("db")
    ap.add_argument("--theta", type=float, default=0.99)
    ap.add_argument(
        "--phase",
        default="rollout",
        choices=["rollout", "train"],
        help="rollout: every training episode; train: the frozen-policy checkpoint evaluations",
    )
    args = ap.parse_args()
    df = metrics_frame(make_engine(args.db, create=False), phase=args.phase, finished_only=True)
    df = df[df["theta"].isna() | (df["theta"] == args.theta)]
    df = latest_config(df[df["preset"] == "paper"])
    print(
        "| domain | algorithm | unsafe % during learning, mean of per-seed rates [95 % t] "
        "| pooled [95 % Wilson] | episodes |"
    )
    print("|---|---|---|---|---|")
    for (env, algo), g in df.groupby(["env", "algo"]):
        per_seed = g.groupby("seed").agg(
            unsafe=("unsafe", "sum"), episodes=("episodes", "sum"), st=("started_terminal", "sum")
        )
        decided = per_seed["episodes"] - per_seed["st"]
        rates = 100 * per_seed["unsafe"] / decided
        ci = mean_ci(rates.to_numpy(), (0.0, 100.0))
        ci_s = f"[{ci[0]:.2f}, {ci[1]:.2f}]" if ci else f"({TOO_FEW})"
        u, n = int(per_seed["unsafe"].sum()), int(decided.sum())
        wl, wh = wilson_interval(u, n)
        episodes = int(per_seed["episodes"].sum())
        print(
            f"| {env} | {algo} | {rates.mean():.2f} {ci_s} | "
            f"{100 * u / n:.2f} [{100 * wl:.2f}, {100 * wh:.2f}] | {episodes} |"
        )


if __name__ == "__main__":
    main()
