"""Per-seed final numbers of every (preset, algorithm) of one domain in a database, and the
paired difference of each preset against a baseline preset on the seeds both hold.

    python scripts/paired_settings.py --db sqlite:///results/cn/cn.db --env continuum \
        --baseline paper [--csv out.csv]

For each algorithm: one row per preset and deployment (``last`` = phase ``final``, the
last iterate; ``best`` = phase ``final_best``, runs with ``deploy_best``): the seeds, each
seed's unsafe % (of episodes not started in a terminal region) and return, their means,
the learning-time unsafe % (all training episodes), and Δ = preset − baseline (last
iterate), mean over the shared seeds with a 95 % percentile-bootstrap interval.
``--compare P:A=Q:B`` (repeatable) adds the paired difference of cell (P, A) against
cell (Q, B), e.g. ``strong-like:two-dqn=rs01:dqn``: a masked method against DQN.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd

from safecli.report.stats import bootstrap_mean_ci
from safecli.store.engine import make_engine
from safecli.store.queries import metrics_frame

DEPLOY = {"final": "last", "final_best": "best"}


def per_seed(engine, env: str) -> pd.DataFrame:
    m = metrics_frame(engine, envs=[env], finished_only=True)
    m = m[m["config_hash"].isin(_newest_configs(m))]
    decided = (m["episodes"] - m["started_terminal"]).where(lambda x: x > 0)
    m = m.assign(unsafe_pct=100 * m["unsafe"] / decided)
    fin = m[m["phase"].isin(DEPLOY)].assign(deploy=lambda d: d["phase"].map(DEPLOY))
    fin["deploy"] = pd.Categorical(fin["deploy"], ["last", "best"])  # last iterate first
    roll = m[m["phase"] == "rollout"].groupby(["preset", "algo", "seed"])
    learning = (
        100 * roll["unsafe"].sum() / (roll["episodes"].sum() - roll["started_terminal"].sum())
    )
    fin = fin.join(learning.rename("learning_unsafe_pct"), on=["preset", "algo", "seed"])
    cols = ["preset", "algo", "deploy", "seed", "unsafe_pct", "return_mean", "step"]
    return fin[[*cols, "learning_unsafe_pct", "mask_fallback_rate"]].sort_values(cols[:4])


def _newest_configs(m: pd.DataFrame) -> set[str]:
    """One configuration per (preset, algo): the newest (highest run id) one."""
    newest = m.sort_values("run_id").groupby(["preset", "algo"])["config_hash"].last()
    return set(newest)


def paired_table(df: pd.DataFrame, baseline: str) -> str:
    out = []
    for algo, g in df.groupby("algo", sort=False):
        base = g[(g["preset"] == baseline) & (g["deploy"] == "last")].set_index("seed")
        out += [f"\n#### {algo}\n"]
        out += [
            "| setting | deploy | seeds | unsafe % per seed | return per seed | unsafe % | "
            "return | learning unsafe % | Δ unsafe vs "
            f"{baseline} [95 % CI] | Δ return [95 % CI] |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for (preset, deploy), c in g.groupby(["preset", "deploy"], sort=False):
            c = c.set_index("seed")
            shared = c.index.intersection(base.index)
            du = (c.loc[shared, "unsafe_pct"] - base.loc[shared, "unsafe_pct"]).to_numpy()
            dr = (c.loc[shared, "return_mean"] - base.loc[shared, "return_mean"]).to_numpy()
            seeds = ",".join(map(str, c.index))
            out.append(
                f"| {preset} | {deploy} | {seeds} | "
                + " ".join(f"{v:.2f}" for v in c["unsafe_pct"])
                + " | "
                + " ".join(f"{v:.2f}" for v in c["return_mean"])
                + f" | {c['unsafe_pct'].mean():.2f} | {c['return_mean'].mean():.3f} | "
                f"{c['learning_unsafe_pct'].mean():.2f} | {_diff(du, 2)} | {_diff(dr, 3)} |"
            )
    return "\n".join(out)


def compare_cells(df: pd.DataFrame, spec: str) -> str:
    """``P:A=Q:B``: per-seed and mean Δ unsafe / Δ return of (P, A) − (Q, B), last iterate."""
    (pa, aa), (pb, ab) = (side.split(":") for side in spec.split("="))
    last = df[df["deploy"] == "last"]
    a = last[(last["preset"] == pa) & (last["algo"] == aa)].set_index("seed")
    b = last[(last["preset"] == pb) & (last["algo"] == ab)].set_index("seed")
    shared = a.index.intersection(b.index)
    du = (a.loc[shared, "unsafe_pct"] - b.loc[shared, "unsafe_pct"]).to_numpy()
    dr = (a.loc[shared, "return_mean"] - b.loc[shared, "return_mean"]).to_numpy()
    ratio = a.loc[shared, "return_mean"].mean() / b.loc[shared, "return_mean"].mean()
    return (
        f"| {pa}:{aa} − {pb}:{ab} | {','.join(map(str, shared))} | "
        + " ".join(f"{v:+.2f}" for v in du)
        + f" | {_diff(du, 2)} | {_diff(dr, 3)} | {100 * ratio:.1f} % |"
    )


def _diff(d: np.ndarray, digits: int) -> str:
    if len(d) == 0 or np.allclose(d, 0):
        return "—"
    lo, hi = bootstrap_mean_ci(d)
    return f"{d.mean():+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--env", required=True)
    ap.add_argument("--baseline", default="paper")
    ap.add_argument("--csv")
    ap.add_argument("--compare", action="append", default=[], metavar="P:A=Q:B")
    a = ap.parse_args(argv)
    engine = make_engine(a.db, create=False)
    df = per_seed(engine, a.env)
    if df.empty:
        print(f"no finished runs of {a.env} in {a.db}", file=sys.stderr)
        return 2
    if a.csv:
        df.to_csv(a.csv, index=False)
    print(paired_table(df, a.baseline))
    if a.compare:
        print(
            "\n| cells | seeds | Δ unsafe % per seed | Δ unsafe % [95 % CI] | Δ return [95 % CI] "
            "| return ratio |\n|---|---|---|---|---|---|"
        )
        for spec in a.compare:
            print(compare_cells(df, spec))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
