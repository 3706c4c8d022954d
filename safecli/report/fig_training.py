"""Figures 3 and 4: unsafe percentage and return during training, from the metrics table.

Two rows per figure, one per phase of the metrics:

- ``train``: at each checkpoint the weights are frozen and the deployed (masked, greedy)
  policy is evaluated on fresh episodes — the paper's "each point is obtained by freezing
  the weights";
- ``rollout``: the real exploration episodes that finished since the previous checkpoint —
  what the agent actually did while learning, so this row is the one that shows safety
  *during* learning.

A point's unsafe percentage is unsafe episodes / episodes not started in a terminal
region, per seed; the line is the mean over seeds and the band a 95 % Student-t
interval of that mean over seeds (clipped to [0, 100] for unsafe %; none below 3 seeds).
The x axis counts env steps of all stages: Two-DQN learns ``P_safe`` first (stage 1)
and its reward learner after (stage 2), so its curve is twice as long; a dotted line marks
its stage 2 start.
Runs that are finished, running or interrupted are shown (a sweep in progress plots what
it has), failed runs are not; the legend gives the number of seeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from safecli.report.plotting import (
    ALGO_COLOUR,
    ALGO_LABEL,
    ENV_TITLE,
    FigureResult,
    algo_sort_key,
    new_figure,
    no_data,
    save,
)
from safecli.report.select import one_cell_per_algo, theta_label
from safecli.report.stats import MIN_SEEDS, TOO_FEW, t_mean_ci
from safecli.store.queries import metrics_frame
from safecli.store.schema import ROLLOUT, TRAIN

PHASES = (TRAIN, ROLLOUT)
PHASE_TITLE = {TRAIN: "frozen-policy evaluations", ROLLOUT: "training episodes (rollouts)"}
VALUE_LABEL = {"unsafe_pct": "unsafe trajectories (%)", "return_mean": "discounted return"}

CAPTION_3 = (
    "Sub Hunt during training: percentage of trajectories ending in an unsafe state (left) "
    "and accumulated discounted reward (right) against env steps of training. Top row: "
    "evaluations of the frozen policy at each checkpoint (phase train); bottom row: the "
    "real exploration episodes since the previous checkpoint (phase rollout), which is "
    "what shows safety during learning. Lines: mean over seeds; bands: 95 % Student-t "
    "interval of the mean over seeds (unsafe %: clipped to [0, 100]; none below 3 "
    "seeds). Dotted line: start of "
    "Two-DQN's stage 2 (stage 1 learns P_safe)."
)
CAPTION_4 = (
    "Percentage of trajectories ending in unsafe states during training on Continuum World "
    "(left), Navigation (middle) and Urban Driving (right); VI-DQN masks with the "
    "value-iteration P_safe where the domain has a model. Top row: frozen-policy "
    "evaluations (phase train); bottom row: the exploration episodes themselves (phase "
    "rollout). Mean over seeds with 95 % Student-t bands over seeds (clipped to [0, 100]; "
    "none below 3 seeds); dotted line: start of Two-DQN's stage 2."
)


def unsafe_points(metrics: pd.DataFrame) -> pd.DataFrame:
    """Per metric row: unsafe % over episodes not started terminal (NaN when none)."""
    df = metrics.copy()
    decided = (df["episodes"] - df["started_terminal"]).astype(float)
    df["unsafe_pct"] = 100.0 * df["unsafe"] / decided.where(decided > 0)
    return df


def seed_bands(points: pd.DataFrame, value: str) -> pd.DataFrame:
    """Per (algo, θ, step): mean of ``value`` over seeds and its 95 % t interval."""
    rows = []
    keys = ["algo", "theta", "step"]
    for (algo, theta, step), g in points.groupby(keys, dropna=False, sort=True):
        vals = g[value].to_numpy(dtype=float)
        vals = vals[~np.isnan(vals)]
        if len(vals) == 0:
            continue
        lo, hi = t_mean_ci(vals, bounds=(0.0, 100.0) if value == "unsafe_pct" else None)
        rows.append(
            dict(
                algo=algo,
                theta=theta,
                step=step,
                mean=float(vals.mean()),
                lo=lo,
                hi=hi,
                seeds=len(vals),
                stage=int(g["stage"].max()),
            )
        )
    return pd.DataFrame(
        rows, columns=["algo", "theta", "step", "mean", "lo", "hi", "seeds", "stage"]
    )


def plot_bands(ax, bands: pd.DataFrame, value: str, labels: dict[str, str]) -> None:
    """One line and band per algorithm; a dotted line where Two-DQN's stage 2 starts."""
    for algo in sorted(bands["algo"].unique(), key=algo_sort_key):
        b = bands[bands["algo"] == algo].sort_values("step")
        colour = ALGO_COLOUR.get(algo, "black")
        ax.plot(b["step"], b["mean"], "-o", ms=3, color=colour, label=labels.get(algo, algo))
        ax.fill_between(b["step"], b["lo"], b["hi"], color=colour, alpha=0.2, lw=0)
        stage2 = b.loc[b["stage"] >= 2, "step"]
        if len(stage2) and (b["stage"] == 1).any():
            start = b.loc[b["stage"] == 1, "step"].max()
            ax.axvline(start, color=colour, ls=":", lw=1)
    ax.set_xlabel("training env steps")
    ax.set_ylabel(VALUE_LABEL[value])
    if value == "unsafe_pct":
        ax.set_ylim(bottom=-2)
    ax.grid(alpha=0.3)


def _legend_labels(cell: pd.DataFrame) -> dict[str, str]:
    labels = {}
    for algo, g in cell.groupby("algo"):
        theta = theta_label(g["theta"].iloc[0])
        seeds = g["seed"].nunique()
        few = f" ({TOO_FEW}: no band)" if seeds < MIN_SEEDS else ""
        extra = ", ".join(x for x in (theta, f"{seeds} seed{'s' * (seeds != 1)}{few}") if x)
        labels[algo] = f"{ALGO_LABEL.get(algo, algo)} ({extra})"
    return labels


def _domain_note(env: str) -> str:
    from safecli.domains.registry import available_domains

    title = ENV_TITLE.get(env, env)
    if env not in available_domains():
        return f"no data: {title}\n(domain not available in this install)"
    return f"no {title} runs in this database"


def training_figure(
    engine, out: Path, name: str, panels: list[tuple[str, str]], caption: str
) -> FigureResult:
    """Rows: phases train and rollout; columns: ``panels`` of (env, value column)."""
    envs = sorted({env for env, _ in panels})
    metrics = metrics_frame(engine, envs=envs)
    metrics = metrics[metrics["status"] != "failed"]
    metrics = (
        unsafe_points(metrics[metrics["phase"].isin(PHASES)]) if not metrics.empty else metrics
    )
    fig, axes = new_figure(len(PHASES), len(panels), 4.6 * len(panels), 7.2)
    notes, run_ids = [], set()
    for c, (env, value) in enumerate(panels):
        cell, preset = one_cell_per_algo(metrics, env) if not metrics.empty else (metrics, None)
        if preset is None and _domain_note(env).replace("\n", " ") not in notes:
            notes.append(_domain_note(env).replace("\n", " "))
        else:
            run_ids.update(int(i) for i in cell["run_id"].unique())
        labels = _legend_labels(cell) if preset is not None else {}
        for r, phase in enumerate(PHASES):
            ax = axes[r, c]
            ax.set_title(f"{ENV_TITLE.get(env, env)} — {PHASE_TITLE[phase]}", fontsize=10)
            if preset is None:
                no_data(ax, _domain_note(env))
                continue
            bands = seed_bands(cell[cell["phase"] == phase], value)
            if bands.empty:
                no_data(ax, f"no {phase}-phase points for {ENV_TITLE.get(env, env)}")
                continue
            plot_bands(ax, bands, value, labels)
            ax.legend(fontsize=7, loc="best")
        if preset is not None:
            axes[0, c].set_title(
                f"{ENV_TITLE.get(env, env)} — {PHASE_TITLE[TRAIN]} (preset {preset})", fontsize=10
            )
    fig.tight_layout()
    files = save(fig, out, name)
    return FigureResult(name, files, caption, notes=notes, run_ids=sorted(run_ids))


def figure3(engine, out: Path) -> FigureResult:
    """Figure 3: Sub Hunt unsafe % (left) and return (right), phases train and rollout."""
    return training_figure(
        engine, out, "fig3", [("subhunt", "unsafe_pct"), ("subhunt", "return_mean")], CAPTION_3
    )


def figure4(engine, out: Path) -> FigureResult:
    """Figure 4: unsafe % on Continuum World, Navigation and Urban Driving."""
    panels = [("continuum", "unsafe_pct"), ("navigation", "unsafe_pct"), ("urban", "unsafe_pct")]
    return training_figure(engine, out, "fig4", panels, CAPTION_4)
