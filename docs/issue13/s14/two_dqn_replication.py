"""Session 14's replication of Navigation Two-DQN's half (docs/issue13/README.md): Two-DQN
(final_best) against DQN (final_best) on seeds 60-69, paired per seed.

python docs/issue13/s14/two_dqn_replication.py docs/issue13/strong.db [more.db ...]
"""

import sys

from confirm import DQN, paired, per_seed

TWO = "7d5cbf1640c51f3a"
SEEDS = range(60, 70)


def main(dbs):
    two = per_seed(dbs, TWO, "final_best")
    dqn = per_seed(dbs, DQN, "final_best")
    seeds = [s for s in SEEDS if s in two and s in dqn]
    paired(two, dqn, seeds, "Two-DQN against DQN, seeds 60-69", "Two-DQN")
    shared = sorted(set(two) & set(dqn))
    paired(two, dqn, shared, f"pooled, {len(shared)} shared seeds (a look)", "Two-DQN")
    print("seed,two_unsafe_pct,dqn_unsafe_pct,two_return,dqn_return")
    for s in seeds:
        print(f"{s},{two[s][0]:.4f},{dqn[s][0]:.4f},{two[s][1]:.3f},{dqn[s][1]:.3f}")


if __name__ == "__main__":
    main(sys.argv[1:])
