"""The Sub Hunt tuning table of REPRODUCTION.md from reports/subhunt_tuning.csv.

Per variant × algorithm: unsafe % (mean of per-seed rates) and return, each the mean over
seeds with its 95 % Student-t interval (rates clipped to [0, 100]; "n < 3" below 3 seeds).

    python scripts/tuning_table.py [reports/subhunt_tuning.csv]
"""

from __future__ import annotations

import sys

import pandas as pd

from safecli.algorithms import table_key
from safecli.report.stats import TOO_FEW, mean_ci


def _cell(values, digits: int, bounds=None) -> str:
    ci = mean_ci(values, bounds)
    tail = f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]" if ci else f"({TOO_FEW})"
    return f"{values.mean():.{digits}f} {tail}"


def main(path: str) -> None:
    df = pd.read_csv(path)
    df["rate"] = 100 * df["unsafe"] / (df["episodes"] - df["started_terminal"])
    df["order"] = df["variant"].str.split(" ", n=1).str[0].astype(int)
    df["algo_order"] = df["algo"].map(table_key)
    print(
        "| variant (Sub Hunt, θ = 0.99 unless said) | algorithm | seeds "
        "| unsafe % at test [95 % t] | return [95 % t] |"
    )
    print("|---|---|---|---|---|")
    for (_, variant, _, algo), g in df.groupby(["order", "variant", "algo_order", "algo"]):
        name = variant.split(" ", 1)[1]
        rate = _cell(g["rate"].to_numpy(), 3, (0.0, 100.0))
        ret = _cell(g["return_mean"].to_numpy(), 2)
        print(f"| {name} | {algo} | {len(g)} | {rate} | {ret} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "reports/subhunt_tuning.csv")
