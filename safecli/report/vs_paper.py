"""``safecli report vs-paper``: the paper's Table 1 beside ours, cell by cell.

The paper reports one number per cell (Zhan, Bouton & Kochenderfer, Table 1: the mean
discounted return and the percentage of 10 000 test episodes ending unsafe; no seeds or
intervals). Ours are Table 1's (`safecli.report.table1`): the mean over seeds with a 95 %
Student-t interval of that mean, unsafe % as the mean of the per-seed rates, and the
paired difference to DQN on the same seeds. VI-DQN has no Table 1 entry in the paper; it
is shown where this database has it. The preset shown is ``paper`` when the database has
it, else the one Table 1 shows first.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from safecli.domains.registry import domain_key
from safecli.report.names import domain_title, label
from safecli.report.output import write_text_atomic
from safecli.report.select import pick_preset

# Table 1 of the paper: (return, unsafe %) per domain and algorithm.
PAPER_TABLE1: dict[str, dict[str, tuple[float, float]]] = {
    "subhunt": {"dqn": (83.308, 0.35), "two-dqn": (83.782, 0.00), "joint-dqn": (82.500, 0.00)},
    "continuum": {"dqn": (6.218, 0.87), "two-dqn": (5.674, 0.07), "joint-dqn": (6.052, 0.22)},
    "navigation": {"dqn": (32.507, 9.77), "two-dqn": (39.090, 0.54), "joint-dqn": (40.030, 0.64)},
    "urban": {"dqn": (0.498, 0.51), "two-dqn": (0.408, 0.07), "joint-dqn": (0.501, 0.31)},
}
SHOWN = ("dqn", "two-dqn", "joint-dqn", "vi-dqn")


def _interval(ci, digits: int, seeds: int) -> str:
    if ci is None or (isinstance(ci, float) and ci != ci):
        return " (n < 3)" if seeds < 3 else ""
    return f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def comparison_frame(table: pd.DataFrame) -> tuple[str | None, pd.DataFrame]:
    """One row per (domain, algorithm) of the paper's table and of VI-DQN where run."""
    preset = pick_preset(table) if not table.empty else None
    ours = {}
    if preset is not None:
        t = table[table["preset"] == preset]
        ours = {(r.env, r.algo): r for r in t.itertuples()}
    envs = sorted({*PAPER_TABLE1, *(e for e, _ in ours)}, key=domain_key)
    rows = []
    for env in envs:
        for algo in SHOWN:
            paper = PAPER_TABLE1.get(env, {}).get(algo)
            r = ours.get((env, algo))
            if paper is None and r is None:
                continue
            seeds = int(r.seeds) if r is not None else 0
            rows.append(
                {
                    "env": env,
                    "algo": algo,
                    "paper_return": None if paper is None else paper[0],
                    "paper_unsafe_pct": None if paper is None else paper[1],
                    "return_mean": None if r is None else r.return_mean,
                    "return_ci": None if r is None else r.return_ci,
                    "unsafe_pct": None if r is None else r.unsafe_pct,
                    "unsafe_ci": None if r is None else r.unsafe_ci,
                    "unsafe_diff_dqn": getattr(r, "unsafe_diff_dqn", None),
                    "unsafe_diff_dqn_ci": getattr(r, "unsafe_diff_dqn_ci", None),
                    "seeds": seeds,
                    "episodes_per_seed": (int(r.episodes) // seeds) if seeds else None,
                }
            )
    return preset, pd.DataFrame(rows)


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and v != v)


def to_markdown(preset: str | None, df: pd.DataFrame) -> str:
    lines = [
        f"### Table 1 of the paper beside ours — preset `{preset or '—'}`\n",
        "| domain | algorithm | paper return | our return [95 % t CI] | paper unsafe % | "
        "our unsafe % [95 % t CI] | Δ unsafe vs DQN, paired [95 % t CI] | seeds × episodes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in df.itertuples():
        pr = "—" if _missing(r.paper_return) else f"{r.paper_return:.3f}"
        pu = "—" if _missing(r.paper_unsafe_pct) else f"{r.paper_unsafe_pct:.2f}"
        if _missing(r.return_mean):
            ours_r = ours_u = "not run"
            diff = n = "—"
        else:
            ours_r = f"{r.return_mean:.3f}{_interval(r.return_ci, 3, r.seeds)}"
            ours_u = f"{r.unsafe_pct:.2f}{_interval(r.unsafe_ci, 2, r.seeds)}"
            diff = "—"
            if not _missing(r.unsafe_diff_dqn):
                diff = f"{r.unsafe_diff_dqn:+.2f}{_interval(r.unsafe_diff_dqn_ci, 2, r.seeds)}"
            n = f"{int(r.seeds)} × {int(r.episodes_per_seed)}"
        lines.append(
            f"| {domain_title(r.env)} | {label(r.algo)} | {pr} | {ours_r} | {pu} | {ours_u} | "
            f"{diff} | {n} |"
        )
    lines.append(
        "\nThe paper gives one number per cell (10 000 test episodes; no seeds or intervals). "
        "Ours: the mean over seeds with a 95 % Student-t interval of the mean (unsafe %: the "
        "mean of per-seed rates over episodes that did not start in a terminal region, its "
        "interval clipped to [0, 100]); Δ unsafe vs DQN: the mean per-seed difference to DQN "
        "on the same seeds, in percentage points, with its t interval. VI-DQN has no entry "
        "in the paper's Table 1."
    )
    return "\n".join(lines)


def write_vs_paper(table: pd.DataFrame, out: Path) -> tuple[str, list[Path]]:
    preset, df = comparison_frame(table)
    text = to_markdown(preset, df)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "vs_paper.md", out / "vs_paper.json"
    write_text_atomic(md, text + "\n")
    records = [] if df.empty else json.loads(df.to_json(orient="records"))
    write_text_atomic(js, json.dumps({"preset": preset, "cells": records}, indent=2))
    return text, [md, js]
