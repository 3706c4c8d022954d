"""Table 1 of the paper beside ours (for reports/REPRODUCTION.md).

python scripts/paper_comparison.py reports/table1.json
"""

from __future__ import annotations

import json
import sys

# Zhan, Bouton, Kochenderfer, Table 1: (return, unsafe %) per algorithm, 10 000 episodes.
PAPER = {
    "subhunt": {"dqn": (83.308, 0.350), "two-dqn": (83.782, 0.000), "joint-dqn": (82.500, 0.000)},
    "continuum": {"dqn": (6.218, 0.870), "two-dqn": (5.674, 0.070), "joint-dqn": (6.052, 0.220)},
    "navigation": {
        "dqn": (32.507, 9.770),
        "two-dqn": (39.090, 0.540),
        "joint-dqn": (40.030, 0.640),
    },
    "urban": {"dqn": (0.498, 0.510), "two-dqn": (0.408, 0.070), "joint-dqn": (0.501, 0.310)},
}
TITLES = {
    "subhunt": "Sub Hunt",
    "continuum": "Continuum World",
    "navigation": "Navigation",
    "urban": "Urban Driving",
}


def _ci(ci, digits, seeds):
    if not ci:
        return " (n < 3)" if seeds < 3 else ""
    return f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def main(path: str) -> None:
    with open(path) as f:
        records = json.load(f)
    rows = {(r["env"], r["algo"]): r for r in records if r.get("preset") == "paper"}
    print(
        "| domain | algorithm | paper return | our return [95 % t CI] | paper unsafe % "
        "| our unsafe %, mean of seeds [95 % t CI] | Δ unsafe vs DQN, paired [95 % t CI] "
        "| seeds × episodes |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for env, algos in PAPER.items():
        for algo in [*algos, "vi-dqn"]:
            ours = rows.get((env, algo))
            paper = algos.get(algo)
            pr = f"{paper[0]:.3f}" if paper else "—"
            pu = f"{paper[1]:.2f}" if paper else "—"
            if ours is None or ours["return_mean"] is None:
                if paper:
                    print(f"| {TITLES[env]} | {algo} | {pr} | not run | {pu} | not run | — |")
                continue
            k = ours["seeds"]
            r = f"{ours['return_mean']:.3f}{_ci(ours['return_ci'], 3, k)}"
            u = f"{ours['unsafe_pct']:.2f}{_ci(ours['unsafe_ci'], 2, k)}"
            d = ours.get("unsafe_diff_dqn")
            d = "—" if d is None else f"{d:+.2f}{_ci(ours['unsafe_diff_dqn_ci'], 2, k)}"
            n = f"{k} × {ours['episodes'] // max(1, k)}"
            print(f"| {TITLES[env]} | {algo} | {pr} | {r} | {pu} | {u} | {d} | {n} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "reports/table1.json")
