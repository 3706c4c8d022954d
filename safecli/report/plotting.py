"""What every figure shares: colours per algorithm, the styles, saving, "no data" panels.

Figures are built with matplotlib's object-oriented API (``matplotlib.figure.Figure``, no
pyplot), so importing this module never switches the caller's backend: a notebook that
imports safecli keeps its inline backend.

Every figure is always written (PNG and PDF), also from an empty database: a panel with
nothing to show carries a grey "no data" note saying why. One rule for every report, so
``index.html`` always has the same images to point at.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

ALGO_ORDER = ["dqn", "vi-dqn", "two-dqn", "joint-dqn", "tabular-safety"]
ALGO_LABEL = {
    "dqn": "DQN",
    "vi-dqn": "VI-DQN",
    "two-dqn": "Two-DQN",
    "joint-dqn": "Joint-DQN",
    "tabular-safety": "tabular P_safe",
}
ALGO_COLOUR = {
    "dqn": "tab:gray",
    "vi-dqn": "tab:orange",
    "two-dqn": "tab:blue",
    "joint-dqn": "tab:green",
    "tabular-safety": "tab:purple",
}
ENV_TITLE = {
    "subhunt": "Sub Hunt",
    "continuum": "Continuum World",
    "navigation": "Navigation",
    "urban": "Urban Driving",
    "highway": "highway-env intersection",
}
FORMATS = ("png", "pdf")


@dataclass
class FigureResult:
    """What a figure function made: its files, caption, and notes for the reader."""

    name: str
    files: list[Path]
    caption: str
    notes: list[str] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    run_ids: list[int] = field(default_factory=list)  # the runs behind it (provenance)

    def message(self) -> str:
        lines = [f"{self.name}: wrote " + ", ".join(str(f) for f in self.files)]
        lines += [f"{self.name}: {n}" for n in self.notes]
        return "\n".join(lines)


def algo_sort_key(algo: str) -> int:
    return ALGO_ORDER.index(algo) if algo in ALGO_ORDER else len(ALGO_ORDER)


def new_figure(rows: int, cols: int, width: float, height: float, **kw):
    """A figure and a 2-D array of axes (always 2-D, so callers can index ``ax[r, c]``)."""
    fig = Figure(figsize=(width, height), **kw)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def no_data(ax, message: str) -> None:
    """Mark an axes as having nothing to show, saying why."""
    ax.text(
        0.5,
        0.5,
        message,
        ha="center",
        va="center",
        wrap=True,
        fontsize=9,
        color="0.35",
        transform=ax.transAxes,
        bbox={"boxstyle": "round", "fc": "0.95", "ec": "0.7"},
    )
    ax.set_xticks([])
    ax.set_yticks([])


def save(fig, out: Path, name: str) -> list[Path]:
    """Write ``name.png`` and ``name.pdf`` under ``out``; close the figure."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for ext in FORMATS:
        path = out / f"{name}.{ext}"
        fig.savefig(path, dpi=150 if ext == "png" else None, bbox_inches="tight")
        files.append(path)
    return files
