"""Session 14's confirmation (docs/issue13/README.md): Navigation Joint-DQN with
mask_after_goals = 1 (final_best_rule) against DQN (final_best), paired per seed.

python docs/issue13/s14/confirm.py docs/issue13/strong.db [more.db ...]
"""

import sqlite3
import sys

import numpy as np

from safecli.report.claims import verdict
from safecli.report.paired import paired_comparison

JOINT, DQN = "4cf3187159308f6b", "0ba648ca99a8d398"
PRIMARY = range(60, 95)


def per_seed(dbs, config_hash, phase):
    """seed -> (unsafe % of the final episodes, mean return, training goals)."""
    out = {}
    for db in dbs:
        con = sqlite3.connect(db)
        rows = con.execute(
            "select r.seed, m.unsafe, m.episodes, m.return_mean, r.id from runs r"
            " join metrics m on m.run_id = r.id"
            " where r.config_hash = ? and m.phase = ? and r.status = 'finished'",
            (config_hash, phase),
        ).fetchall()
        for seed, unsafe, episodes, ret, run_id in rows:
            (goals,) = con.execute(
                "select coalesce(sum(goal), 0) from metrics where run_id = ? and phase = 'rollout'",
                (run_id,),
            ).fetchone()
            out[seed] = (100.0 * unsafe / episodes, ret, goals)
    return out


def paired(joint, dqn, seeds, label, name="Joint-DQN"):
    """The checks `report goals` makes, by its own functions: unsafe % below DQN's, and
    return at >= 95 % of DQN's (a margin of 5 % of DQN's mean return)."""
    unsafe = paired_comparison(
        {s: joint[s][0] for s in seeds}, {s: dqn[s][0] for s in seeds}, higher_is_better=False
    )
    base = {s: dqn[s][1] for s in seeds}
    margin = 0.05 * abs(float(np.mean(list(base.values()))))
    ret = paired_comparison({s: joint[s][1] for s in seeds}, base, margin=margin)
    d = np.array([joint[s][0] - dqn[s][0] for s in seeds])
    lo, hi = unsafe.diff_ci
    print(
        f"{label}: n = {unsafe.n}; {name} {np.mean([joint[s][0] for s in seeds]):.3f} % vs"
        f" DQN {np.mean([dqn[s][0] for s in seeds]):.3f} %, paired {unsafe.diff_mean:+.3f} pp"
        f" [{lo:+.3f}, {hi:+.3f}] (95 % t), one-sided p = {unsafe.p_better:.3g} (of 'worse':"
        f" {unsafe.p_worse:.3g}): {verdict(unsafe)}; return"
        f" {np.mean([joint[s][1] for s in seeds]):.2f} vs {np.mean(list(base.values())):.2f},"
        f" >= 95 % p = {ret.p_better:.3g}: {verdict(ret)}; safer {(d < 0).sum()}, worse"
        f" {(d > 0).sum()}, tied {(d == 0).sum()}"
    )


def main(dbs):
    joint = per_seed(dbs, JOINT, "final_best_rule")
    dqn = per_seed(dbs, DQN, "final_best")
    primary = [s for s in PRIMARY if s in joint and s in dqn]
    missing = [s for s in PRIMARY if s not in primary]
    if missing:
        print(f"missing seeds of the primary set: {missing}")
    paired(joint, dqn, primary, "PRIMARY seeds 60-94")
    shared = sorted(set(joint) & set(dqn))
    paired(joint, dqn, shared, f"pooled, seeds {shared[0]}-{shared[-1]} (a look)")
    no_goal = [s for s in sorted(joint) if joint[s][2] == 0]
    print(f"Joint-DQN seeds without a training goal: {no_goal or 'none'}")
    print("seed,joint_unsafe_pct,dqn_unsafe_pct,joint_return,dqn_return,joint_goals,dqn_goals")
    for s in primary:
        j, q = joint[s], dqn[s]
        print(f"{s},{j[0]:.4f},{q[0]:.4f},{j[1]:.3f},{q[1]:.3f},{j[2]},{q[2]}")


if __name__ == "__main__":
    main(sys.argv[1:])
