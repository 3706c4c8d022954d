"""Choosing which runs a figure shows, the same way for every figure.

A database can hold several presets (e.g. ``quick`` and ``paper``) and several θ per masked
algorithm. A figure of one domain shows one preset — ``paper`` when it has data, else the
preset with the most runs — and, outside the θ sweep, θ = 0.99 (the paper's) when present,
else the largest θ there is. Unmasked algorithms (θ = None) are always kept. When a cell
(domain, algorithm, θ, preset) holds runs of several configurations — experiments.toml
changed between runs, which gives the new runs a new config hash — only the newest
configuration's runs are shown, never a mix — the newest that has *finished* runs, so a
newer configuration whose runs all failed (or have not finished yet) never hides finished
results; Table 1 lists such runs separately.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

PAPER_PRESET = "paper"
PAPER_THETA = 0.99
# Seeds from here on are reserved for confirmation runs under a committed plan
# (reports/*/PLAN.md): no design choice may use them, and the reports show them apart.
CONFIRMATION_FROM = 1000


def pick_preset(df: pd.DataFrame) -> str | None:
    """The preset a figure shows from the rows in ``df`` (which must have a preset column)."""
    if df.empty:
        return None
    presets = df["preset"].value_counts()
    return PAPER_PRESET if PAPER_PRESET in presets.index else str(presets.index[0])


def latest_config(df: pd.DataFrame) -> pd.DataFrame:
    """Per (preset, env, algo, θ): only the rows of the newest configuration with a finished
    run (the newest configuration where none has finished yet)."""
    if df.empty or "config_hash" not in df.columns:
        return df
    keys = [df["preset"], df["env"], df["algo"], df["theta"].fillna(-1.0)]
    by_age = df["run_id"].sort_values().index
    ordered = df.loc[by_age]
    groups = [k.loc[by_age] for k in keys]
    newest = ordered.groupby(groups)["config_hash"].transform("last")
    if "status" in df.columns:
        done = ordered["config_hash"].where(ordered["status"] == "finished")
        newest_done = done.groupby(groups).transform("last")  # last non-null
        newest = newest_done.fillna(newest)
    return df[df["config_hash"] == newest.reindex(df.index)]


def pick_theta(df: pd.DataFrame) -> pd.DataFrame:
    """Keep, per algorithm, θ = 0.99 if present else its largest θ (θ = None rows stay),
    and per cell the newest configuration only (`latest_config`)."""
    if df.empty:
        return df
    df = latest_config(df)
    keep = []
    for _, g in df.groupby("algo", sort=False):
        thetas = sorted(t for t in g["theta"].dropna().unique())
        if not thetas:
            keep.append(g)
            continue
        chosen = PAPER_THETA if any(np.isclose(thetas, PAPER_THETA)) else thetas[-1]
        keep.append(g[np.isclose(g["theta"].astype(float), chosen)])
    return pd.concat(keep) if keep else df.iloc[0:0]


def one_cell_per_algo(df: pd.DataFrame, env: str) -> tuple[pd.DataFrame, str | None]:
    """Rows of ``env`` at its chosen preset and, per algorithm, its chosen θ."""
    sub = df[df["env"] == env]
    preset = pick_preset(sub)
    if preset is None:
        return sub, None
    return pick_theta(sub[sub["preset"] == preset]), preset


def theta_label(theta) -> str:
    """The label «θ = 0.99» of a masked algorithm; empty for an unmasked one."""
    if theta is None or (isinstance(theta, float) and np.isnan(theta)):
        return ""
    return f"θ = {float(theta):g}"
