"""Figure 7: the θ sweep — collisions, return and steps to goal against θ (phase final).

The domain is Urban Driving when it has runs at several θ, else the domain with the most
θ values among its masked runs (``safecli sweep-theta ENV`` makes such runs). Per θ and
algorithm, from the final evaluations of finished runs:

- collisions %: unsafe episodes over episodes not started terminal, **pooled over seeds**,
  with a 95 % Wilson score interval of the pooled rate;
- return and steps to goal (``goal_steps_mean``, the mean length of the episodes that
  reached the goal): mean over seeds with a 95 % Student-t interval over seeds (none below
  3 seeds).

DQN ignores θ, so it is one horizontal line with its interval as a band across the θ
range. The preset is chosen as in `safecli.report.select`. Where a masked algorithm's
safe set was empty in more than 90 % of its final-evaluation steps (its learned ``P_safe``
is below θ nearly everywhere, typical of short budgets) a note says so: its policy is then
``argmax P_safe`` whatever θ is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from safecli.algorithms import theta_sweep_algorithms
from safecli.core.metrics import unsafe_pct
from safecli.report.plotting import (
    ALGO_COLOUR,
    ALGO_LABEL,
    ENV_TITLE,
    FigureResult,
    algo_sort_key,
    new_figure,
    no_data,
    save,
    shared_legend,
)
from safecli.report.select import latest_config, pick_preset
from safecli.report.stats import t_mean_ci, wilson_interval
from safecli.store.queries import metrics_frame
from safecli.store.schema import FINAL

PREFERRED_ENV = "urban"
FALLBACK_WARN = 0.9  # share of steps with an empty safe set above which a note is added
COLLISION_DOMAINS = ("urban", "navigation", "highway")  # where "unsafe" means a crash
VALUES = (
    ("collision_pct", "collisions (%)"),
    ("return_mean", "discounted return"),
    ("goal_steps_mean", "steps to goal"),
)

CAPTION = (
    "Influence of the safety threshold θ on the final evaluations: collisions (unsafe "
    "episodes, %), accumulated discounted reward and steps to reach the goal for DQN "
    "(θ-independent, horizontal line), VI-DQN and Two-DQN. "
    "Collisions: rate pooled over seeds at each θ with its 95 % Wilson interval. Return "
    "and steps: mean over seeds with a 95 % Student-t interval over seeds (none below 3 "
    "seeds, n < 3). DQN's interval is the band around its line."
)


def sweep_env(finals: pd.DataFrame) -> str | None:
    """Urban Driving if it has several θ, else the domain with the most θ (None if none)."""
    masked = finals[finals["theta"].notna()]
    counts = masked.groupby("env")["theta"].nunique()
    counts = counts[counts >= 2]
    if counts.empty:
        return None
    return PREFERRED_ENV if PREFERRED_ENV in counts.index else str(counts.idxmax())


def theta_points(finals: pd.DataFrame) -> pd.DataFrame:
    """Per (algo, θ): pooled collision % with Wilson interval; return and steps with
    Student-t intervals over seeds; θ is NaN for the unmasked DQN."""
    rows = []
    for (algo, theta), g in finals.groupby(["algo", "theta"], dropna=False):
        decided = int((g["episodes"] - g["started_terminal"]).sum())
        unsafe = int(g["unsafe"].sum())
        lo, hi = wilson_interval(unsafe, decided)
        row = dict(
            algo=algo,
            theta=theta,
            seeds=int(g["seed"].nunique()),
            episodes=decided,
            collision_pct=unsafe_pct(unsafe, g["episodes"].sum(), g["started_terminal"].sum()),
            collision_pct_lo=100 * lo,
            collision_pct_hi=100 * hi,
        )
        row["fallback_rate"] = float(g["mask_fallback_rate"].mean())
        for col in ("return_mean", "goal_steps_mean"):
            vals = g[col].to_numpy(dtype=float)
            vals = vals[~np.isnan(vals)]
            row[col] = float(vals.mean()) if len(vals) else np.nan
            row[f"{col}_lo"], row[f"{col}_hi"] = t_mean_ci(vals)
        rows.append(row)
    return pd.DataFrame(rows)


def figure7(engine, out: Path) -> FigureResult:
    """Draw Figure 7 (θ sweep) and write fig7.png/.pdf."""
    finals = metrics_frame(engine, phase=FINAL, finished_only=True)
    env = sweep_env(finals) if not finals.empty else None
    fig, axes = new_figure(1, len(VALUES), 4.6 * len(VALUES), 4.4, layout="constrained")
    if env is None:
        for ax, (_, label) in zip(axes[0], VALUES, strict=True):
            no_data(
                ax,
                "no θ sweep in this database\n(masked runs at ≥ 2 values of θ;\n"
                "see `safecli sweep-theta`)",
            )
            ax.set_title(label)
        note = "no domain has finished masked runs at two or more θ"
        return FigureResult("fig7", save(fig, out, "fig7"), CAPTION, notes=[note])
    sub = finals[(finals["env"] == env) & finals["algo"].isin(theta_sweep_algorithms())]
    preset = pick_preset(sub)
    sub = latest_config(sub[sub["preset"] == preset])
    points = theta_points(sub)
    thetas = sorted(points["theta"].dropna().unique())
    for ax, (col, label) in zip(axes[0], VALUES, strict=True):
        if col == "collision_pct" and env not in COLLISION_DOMAINS:
            label = "unsafe trajectories (%)"  # "collision" would be wrong off the road
        _plot_sweep(ax, points, col, thetas)
        ax.set_xticks(thetas)
        ax.set_xlabel("safety threshold θ")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    shared_legend(fig, axes)
    fig.suptitle(
        f"θ sweep on {ENV_TITLE.get(env, env)} (preset {preset}, phase final)", fontsize=11
    )
    notes = [
        f"θ sweep on {ENV_TITLE.get(env, env)}, preset {preset}: θ = "
        + ", ".join(f"{t:g}" for t in thetas)
    ]
    stuck = points[points["fallback_rate"] > FALLBACK_WARN]
    for r in stuck.itertuples():
        # Where no action reaches θ the mask plays argmax P_safe, whatever θ is.
        notes.append(
            f"{ALGO_LABEL.get(r.algo, r.algo)} at θ = {r.theta:g}: the mask fell back to "
            f"argmax P_safe in {100 * r.fallback_rate:.0f} % of steps, so θ barely matters there"
        )
    if "dqn" not in set(points["algo"]):
        notes.append("no finished DQN run to draw the θ-independent reference line")
    return FigureResult(
        "fig7",
        save(fig, out, "fig7"),
        CAPTION,
        notes=notes,
        data={"env": env, "preset": preset, "points": points.to_dict(orient="records")},
        run_ids=sorted(int(i) for i in sub["run_id"].unique()),
    )


def _plot_sweep(ax, points: pd.DataFrame, col: str, thetas: list[float]) -> None:
    span = (min(thetas), max(thetas))
    for algo in sorted(points["algo"].unique(), key=algo_sort_key):
        p = points[points["algo"] == algo].sort_values("theta")
        colour = ALGO_COLOUR.get(algo, "black")
        seeds = int(p["seeds"].max())
        # The seed count only: the collision panel's Wilson bars pool episodes and are drawn
        # at any count, so "no interval" would be wrong there (the caption says which).
        label = f"{ALGO_LABEL.get(algo, algo)} ({seeds} seed{'s' * (seeds != 1)})"
        if p["theta"].isna().all():  # θ-independent: a flat line and band
            r = p.iloc[0]
            ax.hlines(r[col], *span, color=colour, ls="--", label=label)
            ax.fill_between(span, r[f"{col}_lo"], r[f"{col}_hi"], color=colour, alpha=0.15, lw=0)
            continue
        err = np.vstack([p[col] - p[f"{col}_lo"], p[f"{col}_hi"] - p[col]])
        ax.errorbar(
            p["theta"],
            p[col],
            yerr=np.nan_to_num(err),
            fmt="-o",
            ms=4,
            capsize=3,
            color=colour,
            label=label,
        )
