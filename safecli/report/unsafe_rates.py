"""Per-seed unsafe rates, the paired values claims 1, 2, 5 and the learned-mask goals compare.

A seed's rate is ``core.metrics.unsafe_pct`` of its counts summed over the rows given
(100 × unsafe / episodes that did not start terminal).
"""

from __future__ import annotations

import pandas as pd

from safecli.core.metrics import unsafe_pct
from safecli.report.select import latest_config, pick_theta
from safecli.store.queries import metrics_frame


def seed_unsafe_rates(df: pd.DataFrame) -> dict[int, float]:
    """Per seed of ``df`` (metric rows): its pooled unsafe % (``unsafe_pct``)."""
    g = df.groupby("seed")[["unsafe", "episodes", "started_terminal"]].sum()
    rates = unsafe_pct(g["unsafe"], g["episodes"], g["started_terminal"])
    return {int(s): float(v) for s, v in zip(g.index, rates, strict=True)}


def learning_unsafe_rates(engine, preset: str) -> dict[tuple[str, str], dict[int, float]]:
    """Per (domain, algorithm) of ``preset``: each seed's unsafe rate over its exploration
    episodes (phase ``rollout``, all of training) — in the cell Table 1 shows (θ = 0.99 or
    the largest, the newest configuration), finished runs only."""
    df = metrics_frame(engine, phase="rollout", finished_only=True)
    df = df[df["preset"] == preset]
    out = {}
    for env, g in df.groupby("env"):
        g = pick_theta(latest_config(g))
        for algo, a in g.groupby("algo"):
            out[(env, algo)] = seed_unsafe_rates(a)
    return out
