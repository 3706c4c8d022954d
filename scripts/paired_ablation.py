"""Per-seed, paired comparison of configurations of one domain (issue 13's ablations).

A configuration is named by the preset it ran under (the ``runs.preset`` column): each
switch gets a preset of its own in a copy of experiments.toml. Per (preset, algorithm, θ)
and seed: the final evaluation's unsafe share and return, the mask fallback rate, the
unsafe share of every real training episode (phase ``rollout``, all stages), and for
Two-DQN the share of the episodes of stage 1's last checkpoint interval that timed out
(the standstill collapse). Then, against ``--baseline``, the per-seed differences of the test
unsafe share (the same seeds, so a paired comparison) with their mean and range, and the
masked cells' differences from the baseline preset's DQN (test and during learning).

    python scripts/paired_ablation.py sqlite:///results/ablate.db --env urban \\
        --baseline base [--markdown]
"""

from __future__ import annotations

import argparse

import pandas as pd
from sqlalchemy import text

from safecli.report.stats import wilson_interval
from safecli.store.engine import make_engine


def per_seed(engine, env: str) -> pd.DataFrame:
    with engine.connect() as c:
        runs = pd.read_sql(
            text(
                "select id, preset, algo, theta, seed, total_steps from runs "
                "where env = :env and status = 'finished'"
            ),
            c,
            params={"env": env},
        )
        m = pd.read_sql(
            text(
                "select run_id, step, phase, stage, episodes, goal, unsafe, timeout, "
                "started_terminal, return_mean, mask_fallback_rate from metrics"
            ),
            c,
        )
    m = m[m.run_id.isin(runs.id)]
    rows = []
    for r in runs.itertuples():
        mine = m[m.run_id == r.id]
        final = mine[mine.phase == "final"].iloc[-1]
        roll = mine[mine.phase == "rollout"]
        decided = (roll.episodes - roll.started_terminal).sum()
        s1 = roll[roll.stage == 1] if r.algo == "two-dqn" else roll.iloc[:0]
        late = s1[s1.step == s1.step.max()]  # the last checkpoint interval of stage 1
        rows.append(
            {
                "preset": r.preset,
                "algo": r.algo,
                "theta": r.theta,
                "seed": r.seed,
                "steps": r.total_steps,
                "test_unsafe": final.unsafe,
                "test_episodes": final.episodes - final.started_terminal,
                "test_unsafe_pct": 100 * final.unsafe / (final.episodes - final.started_terminal),
                "test_return": final.return_mean,
                "test_timeout_pct": 100 * final.timeout / final.episodes,
                "fallback_pct": None
                if pd.isna(final.mask_fallback_rate)
                else 100 * final.mask_fallback_rate,
                "learn_unsafe_pct": 100 * roll.unsafe.sum() / decided if decided else None,
                "stage1_end_timeout_pct": 100 * late.timeout.sum() / late.episodes.sum()
                if len(late)
                else None,
            }
        )
    return pd.DataFrame(rows).sort_values(["algo", "preset", "theta", "seed"])


def summary(df: pd.DataFrame, baseline: str | None) -> pd.DataFrame:
    out = []
    for (preset, algo, theta), g in df.groupby(["preset", "algo", "theta"], dropna=False):
        lo, hi = wilson_interval(int(g.test_unsafe.sum()), int(g.test_episodes.sum()))
        row = {
            "preset": preset,
            "algo": algo,
            "theta": theta,
            "seeds": len(g),
            "test_unsafe_pct": g.test_unsafe_pct.mean(),
            "pooled_wilson95": f"[{100 * lo:.2f}, {100 * hi:.2f}]",
            "test_return": g.test_return.mean(),
            "learn_unsafe_pct": g.learn_unsafe_pct.mean(),
            "stage1_end_timeout_pct": g.stage1_end_timeout_pct.mean(),
        }
        base = df[(df.preset == baseline) & (df.algo == algo)]
        if baseline and len(base) and preset != baseline:
            # Paired by seed against the baseline of the same algorithm (its first θ).
            base = base[base.theta.isna() | (base.theta == base.theta.dropna().min())]
            pair = g.merge(base, on="seed", suffixes=("", "_b"))
            d = pair.test_unsafe_pct - pair.test_unsafe_pct_b
            row["d_unsafe_pp"] = d.mean()
            row["d_range"] = f"[{d.min():+.2f}, {d.max():+.2f}]"
            row["seeds_better"] = f"{int((d < 0).sum())}/{len(d)}"
            row["d_return"] = (pair.test_return - pair.test_return_b).mean()
        dqn = df[(df.preset == baseline) & (df.algo == "dqn")]
        if baseline and len(dqn) and algo != "dqn":
            pair = g.merge(dqn, on="seed", suffixes=("", "_d"))
            d = pair.test_unsafe_pct - pair.test_unsafe_pct_d
            row["vs_dqn_pp"] = d.mean()
            row["vs_dqn_better"] = f"{int((d < 0).sum())}/{len(d)}"
            dl = pair.learn_unsafe_pct - pair.learn_unsafe_pct_d
            row["learn_vs_dqn_pp"] = dl.mean()
        out.append(row)
    return pd.DataFrame(out)


def markdown(df: pd.DataFrame) -> str:
    """A pipe table (pandas' own needs the optional tabulate package)."""

    def cell(v):
        if isinstance(v, float):
            return "" if pd.isna(v) else f"{v:.3f}"
        return str(v)

    lines = ["| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("db")
    ap.add_argument("--env", default="urban")
    ap.add_argument("--baseline", default=None, help="preset the others are paired with")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    df = per_seed(make_engine(args.db), args.env)
    show = markdown if args.markdown else str
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 30)
    print(show(df))
    print()
    print(show(summary(df, args.baseline)))


if __name__ == "__main__":
    main()
