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
Two-DQN learns ``P_safe`` first (stage 1) and its reward learner after (stage 2): its
stage 1 is drawn in a narrow panel of its own and its stage 2 from step 0 beside the other
learners, so a stage 1 as long as the others' whole budget does not squeeze their curves
into a sliver.
Runs that are finished, running or interrupted are shown (a sweep in progress plots what
it has), failed runs are not; one legend per figure gives the number of seeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from safecli.core.metrics import unsafe_pct
from safecli.domains.registry import domains_in_figure
from safecli.report.plotting import (
    ALGO_COLOUR,
    ALGO_LABEL,
    ENV_TITLE,
    FigureResult,
    algo_sort_key,
    kilo,
    no_data,
    save,
    shared_legend,
)
from safecli.report.select import one_cell_per_algo, theta_label
from safecli.report.stats import MIN_SEEDS, TOO_FEW, t_mean_ci
from safecli.store.queries import metrics_frame
from safecli.store.schema import ROLLOUT, TRAIN

PHASES = (TRAIN, ROLLOUT)
PHASE_SHORT = {TRAIN: "frozen policy", ROLLOUT: "exploration"}
VALUE_LABEL = {"unsafe_pct": "unsafe %", "return_mean": "return"}
WIDTH_IN, ROW_IN = 10.0, 2.6  # the screen size; the paper style scales it to the page

CAPTION_3 = (
    "Sub Hunt during training: percentage of trajectories ending in an unsafe state (left) "
    "and accumulated discounted reward (right) against env steps of training. Top row: "
    "evaluations of the frozen policy at each checkpoint (phase train); bottom row: the "
    "real exploration episodes since the previous checkpoint (phase rollout), which is "
    "what shows safety during learning. Lines: mean over seeds; bands: 95 % Student-t "
    "interval of the mean over seeds (unsafe %: clipped to [0, 100]; none below 3 "
    "seeds). Two-DQN's stage 1 (learning P_safe) is drawn in the "
    "narrow panel at the left of each plot; its stage 2 is drawn from step 0."
)
CAPTION_4 = (
    "Percentage of trajectories ending in unsafe states during training on Continuum World "
    "(left), Navigation (middle) and Urban Driving (right); VI-DQN masks with the "
    "value-iteration P_safe where the domain has a model. Top row: frozen-policy "
    "evaluations (phase train); bottom row: the exploration episodes themselves (phase "
    "rollout). Mean over seeds with 95 % Student-t bands over seeds (clipped to [0, 100]; "
    "none below 3 seeds); Two-DQN's stage 1 "
    "is drawn in the narrow panel at the left of each plot, its stage 2 from step 0."
)


def unsafe_points(metrics: pd.DataFrame) -> pd.DataFrame:
    """Per metric row: unsafe % over episodes not started terminal (NaN when none)."""
    df = metrics.copy()
    df["unsafe_pct"] = unsafe_pct(df["unsafe"], df["episodes"], df["started_terminal"])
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


def _stage1_end(b: pd.DataFrame) -> int | None:
    """Last checkpoint step of Two-DQN's stage 1 in a band frame (None if it has none)."""
    if not (b["stage"] == 1).any() or not (b["stage"] >= 2).any():
        return None
    return int(b.loc[b["stage"] == 1, "step"].max())


def _line(ax, b: pd.DataFrame, x, colour: str, label: str | None) -> None:
    ax.plot(x, b["mean"], "-o", ms=3, color=colour, label=label)
    ax.fill_between(x, b["lo"], b["hi"], color=colour, alpha=0.2, lw=0)


def plot_bands(
    ax,
    bands: pd.DataFrame,
    value: str,
    labels: dict[str, str],
    stage1_ax=None,
    *,
    ylabel: str | None = None,
    xlabel: bool = True,
):
    """One line and band per algorithm. Two-DQN's stage 1 (learning P_safe) goes on
    ``stage1_ax`` and its stage 2 is drawn from 0 beside the other learners, so a long
    stage 1 does not squeeze the other curves; without ``stage1_ax`` it is drawn in line
    with a dotted line where stage 2 starts. ``ylabel`` goes on the leftmost axes drawn;
    ``xlabel`` False leaves the x axis unlabelled (a row above another)."""
    for algo in sorted(bands["algo"].unique(), key=algo_sort_key):
        b = bands[bands["algo"] == algo].sort_values("step")
        colour = ALGO_COLOUR.get(algo, "black")
        label = labels.get(algo, algo)
        end = _stage1_end(b) if algo == "two-dqn" else None
        if end is not None and stage1_ax is not None:
            first, second = b[b["stage"] == 1], b[b["stage"] >= 2]
            _line(stage1_ax, first, first["step"], colour, None)
            _line(ax, second, second["step"] - end, colour, label)
            continue
        _line(ax, b, b["step"], colour, label)
        if end is not None:
            ax.axvline(end, color=colour, ls=":", lw=1)
    if xlabel:
        ax.set_xlabel("env steps")
    if ylabel != "":
        (stage1_ax or ax).set_ylabel(ylabel if ylabel is not None else VALUE_LABEL[value])
    for a in (ax, stage1_ax):
        if a is None:
            continue
        if value == "unsafe_pct":
            a.set_ylim(bottom=0)  # the band is clipped at 0 %: so is the axis
        a.grid(alpha=0.3)
        a.xaxis.set_major_formatter(FuncFormatter(kilo))
    if stage1_ax is not None:
        # One tick, at stage 1's length: two labels do not fit the narrow panel.
        stage1_ax.set_xticks([_stage1_end_any(bands)])
        ax.tick_params(labelleft=False)  # shared with the stage-1 panel at its left


def _legend_labels(cell: pd.DataFrame) -> dict[str, str]:
    labels = {}
    for algo, g in cell.groupby("algo"):
        theta = theta_label(g["theta"].iloc[0])
        seeds = g["seed"].nunique()
        few = f", {TOO_FEW}: no band" if seeds < MIN_SEEDS else ""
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
    split = _has_stage1(metrics)
    fig, axes, side = _grid(len(PHASES), len(panels), split)
    notes, run_ids = [], set()
    r_last = len(PHASES) - 1
    for c, (env, value) in enumerate(panels):
        cell, preset = one_cell_per_algo(metrics, env) if not metrics.empty else (metrics, None)
        if preset is None and _domain_note(env).replace("\n", " ") not in notes:
            notes.append(_domain_note(env).replace("\n", " "))
        else:
            run_ids.update(int(i) for i in cell["run_id"].unique())
        labels = _legend_labels(cell) if preset is not None else {}
        for r, phase in enumerate(PHASES):
            ax = axes[r, c]
            if r == 0:
                ax.set_title(ENV_TITLE.get(env, env))
            stage1_ax = side[r, c] if side is not None else None
            bands = (
                seed_bands(cell[cell["phase"] == phase], value)
                if preset is not None
                else pd.DataFrame()
            )
            if bands.empty or stage1_ax is None or _stage1_end_any(bands) is None:
                if stage1_ax is not None:
                    stage1_ax.set_axis_off()
                stage1_ax = None
            if preset is None:
                no_data(ax, _domain_note(env))
                continue
            if bands.empty:
                no_data(ax, f"no {phase}-phase points for {ENV_TITLE.get(env, env)}")
                continue
            if r == 0 and stage1_ax is not None:
                stage1_ax.set_title("stage 1", loc="left")
            # The y label once per row where the columns show the same value.
            same = c > 0 and panels[c - 1][1] == value
            ylabel = "" if same else f"{VALUE_LABEL[value]}, {PHASE_SHORT[phase]}"
            plot_bands(ax, bands, value, labels, stage1_ax, ylabel=ylabel, xlabel=r == r_last)
        if preset is not None and f"shows preset {preset}" not in notes:
            notes.append(f"shows preset {preset}")
    shared_legend(fig, axes, ncol=3)
    files = save(fig, out, name)
    return FigureResult(name, files, caption, notes=notes, run_ids=sorted(run_ids))


def _has_stage1(metrics: pd.DataFrame) -> bool:
    if metrics.empty:
        return False
    two = metrics[metrics["algo"] == "two-dqn"]
    return bool((two["stage"] == 1).any() and (two["stage"] >= 2).any())


def _stage1_end_any(bands: pd.DataFrame) -> int | None:
    two = bands[bands["algo"] == "two-dqn"]
    return _stage1_end(two) if not two.empty else None


def _grid(rows: int, cols: int, split: bool):
    """Main axes ``[rows, cols]`` and, with ``split``, a narrow Two-DQN stage-1 axes to the
    left of each (sharing its y axis); constrained layout keeps room for one legend."""
    fig = Figure(figsize=(WIDTH_IN, ROW_IN * rows + 0.8), layout="constrained")
    if not split:
        return fig, fig.subplots(rows, cols, squeeze=False), None
    gs = fig.add_gridspec(rows, 2 * cols, width_ratios=[1, 3] * cols, wspace=0)
    axes = np.empty((rows, cols), dtype=object)
    side = np.empty((rows, cols), dtype=object)
    for r in range(rows):
        for c in range(cols):
            axes[r, c] = fig.add_subplot(gs[r, 2 * c + 1])
            side[r, c] = fig.add_subplot(gs[r, 2 * c], sharey=axes[r, c])
    return fig, axes, side


def figure3(engine, out: Path) -> FigureResult:
    """Figure 3: Sub Hunt unsafe % (left) and return (right), phases train and rollout."""
    panels = [(env, m) for env in domains_in_figure("fig3") for m in ("unsafe_pct", "return_mean")]
    return training_figure(engine, out, "fig3", panels, CAPTION_3)


def figure4(engine, out: Path) -> FigureResult:
    """Figure 4: unsafe % on Continuum World, Navigation and Urban Driving."""
    panels = [(env, "unsafe_pct") for env in domains_in_figure("fig4")]
    return training_figure(engine, out, "fig4", panels, CAPTION_4)
