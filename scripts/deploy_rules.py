"""Mask rules and thresholds compared at deployment, on the same trained networks.

For every finished run of the cells asked for that kept its policy, the policy is
re-evaluated (``safecli evaluate``'s code path, rows stored in the ``evaluations`` table)
under each rule × θ of the grid on the same episodes (``--eval-seed``), so every
comparison is paired twice: same network, same episodes. Then, per (algo, rule, θ): the
mean over seeds of the unsafe %, the return and the fallback rate, and the paired
difference to the paper's rule at the run's own θ, with a 95 % Student-t interval over
seeds. Pairs already evaluated (same run, kept network, rule, θ, episodes, eval seed) are
reused, so an interrupted sweep resumes. ``--deploy best`` re-evaluates the best checkpoint
that a ``deploy_best`` run keeps instead of its last iterate.

    PYTHONPATH=. python scripts/deploy_rules.py --db sqlite:///results/u60.db --env urban \
        --algo two-dqn --rules absolute,relative,budget --thetas 0.99,0.999 --episodes 2000
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd

from safecli.report.stats import t_mean_ci
from safecli.runner.reevaluate import reevaluate
from safecli.store.engine import make_engine
from safecli.store.paths import results_dir_for
from safecli.store.queries import evaluations_frame, runs_frame


def sweep(engine, db, runs, rules, thetas, episodes, eval_seed, deploy) -> pd.DataFrame:
    done = evaluations_frame(engine)
    done = done[done["checkpoint"].fillna("last") == deploy]  # NULL: the last iterate
    results = results_dir_for(db)
    for run in runs.itertuples():
        for rule in rules:
            for theta in thetas:
                key = (
                    (done["run_id"] == run.id)
                    & np.isclose(done["theta"].astype(float), theta)
                    & (done["mask_rule"].fillna("absolute") == rule)
                    & (done["episodes"] == episodes)
                    & (done["eval_seed"] == eval_seed)
                )
                if key.any():
                    continue
                row = reevaluate(
                    engine, int(run.id), results, theta=theta, episodes=episodes,
                    eval_seed=eval_seed, mask_rule=rule, checkpoint=deploy,
                )  # fmt: skip
                print(
                    f"run {run.id} seed {run.seed} {rule} θ={theta:g}: unsafe {row['unsafe']}"
                    f"/{row['episodes']}, return {row['return_mean']:.3f}",
                    file=sys.stderr,
                )
    ev = evaluations_frame(engine)
    ev = ev[ev["checkpoint"].fillna("last") == deploy]
    ev = ev[ev["run_id"].isin(runs["id"]) & (ev["episodes"] == episodes)]
    ev = ev[ev["eval_seed"] == eval_seed].assign(rule=ev["mask_rule"].fillna("absolute"))
    ev = ev.merge(runs[["id", "seed", "algo", "preset"]], left_on="run_id", right_on="id")
    decided = (ev["episodes"] - ev["started_terminal"]).where(lambda x: x > 0)
    return ev.assign(unsafe_pct=100 * ev["unsafe"] / decided)


def table(ev: pd.DataFrame, base_theta: float) -> pd.DataFrame:
    rows = []
    for (preset, algo, rule, theta), g in ev.groupby(["preset", "algo", "rule", "theta"]):
        base = ev[(ev["preset"] == preset) & (ev["algo"] == algo) & (ev["rule"] == "absolute")]
        base = base[np.isclose(base["theta"], base_theta)].set_index("seed")
        g = g.set_index("seed")
        shared = g.index.intersection(base.index)
        d_u = (g.loc[shared, "unsafe_pct"] - base.loc[shared, "unsafe_pct"]).to_numpy()
        d_r = (g.loc[shared, "return_mean"] - base.loc[shared, "return_mean"]).to_numpy()
        lo, hi = t_mean_ci(d_u)
        rlo, rhi = t_mean_ci(d_r)
        rows.append(
            {
                "preset": preset,
                "algo": algo,
                "rule": rule,
                "theta": theta,
                "seeds": len(g),
                "unsafe_pct": g["unsafe_pct"].mean(),
                "return": g["return_mean"].mean(),
                "fallback": g["mask_fallback_rate"].mean(),
                "d_unsafe_pp": d_u.mean(),
                "d_unsafe_ci": f"[{lo:+.2f}, {hi:+.2f}]",
                "seeds_safer": f"{int((d_u < 0).sum())}/{len(d_u)}",
                "d_return": d_r.mean(),
                "d_return_ci": f"[{rlo:+.3f}, {rhi:+.3f}]",
            }
        )
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--env", required=True)
    ap.add_argument("--algo", default="two-dqn,joint-dqn")
    ap.add_argument("--preset")
    ap.add_argument("--config-hash", help="only this cell's runs (a database with several)")
    ap.add_argument("--seeds", help="only these seeds, e.g. 0-4 or 5,6,7 (selection vs held-out)")
    ap.add_argument("--rules", default="absolute,relative,budget")
    ap.add_argument("--thetas", default="0.99,0.999")
    ap.add_argument("--base-theta", type=float, default=0.99)
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--eval-seed", type=int, default=0)
    ap.add_argument("--deploy", choices=["last", "best"], default="last", help="kept network")
    ap.add_argument("--csv")
    a = ap.parse_args()
    engine = make_engine(a.db)
    runs = runs_frame(engine).rename(columns={"run_id": "id"})
    runs = runs[(runs["env"] == a.env) & runs["algo"].isin(a.algo.split(","))]
    runs = runs[runs["status"] == "finished"]
    if a.preset:
        runs = runs[runs["preset"] == a.preset]
    if a.config_hash:
        runs = runs[runs["config_hash"] == a.config_hash]
    if a.seeds:
        runs = runs[runs["seed"].isin(_seed_list(a.seeds))]
    thetas = [float(t) for t in a.thetas.split(",")]
    ev = sweep(engine, a.db, runs, a.rules.split(","), thetas, a.episodes, a.eval_seed, a.deploy)
    out = table(ev, a.base_theta)
    if a.csv:
        ev.to_csv(a.csv, index=False)
    print(markdown(out))


def _seed_list(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def markdown(df: pd.DataFrame) -> str:
    cells = df.map(lambda v: f"{v:.3f}" if isinstance(v, float) else str(v))
    if "theta" in df:
        cells["theta"] = df["theta"].map(lambda t: f"{t:g}")  # 0.9999 is not 1.000
    lines = ["| " + " | ".join(df.columns) + " |", "|---" * len(df.columns) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in cells.itertuples(index=False)]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
