"""What every figure shares: colours per algorithm, the styles, saving, "no data" panels.

Figures are built with matplotlib's object-oriented API (``matplotlib.figure.Figure``, no
pyplot), so importing this module never switches the caller's backend: a notebook that
imports safecli keeps its inline backend.

Every figure is always written (PNG and PDF), also from an empty database: a panel with
nothing to show carries a grey "no data" note saying why. One rule for every report, so
``index.html`` always has the same images to point at.
"""

from __future__ import annotations

import contextlib
import contextvars
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.figure import Figure
from matplotlib.text import Text

from safecli.algorithms import ALGORITHMS, plot_key
from safecli.domains.registry import DOMAINS
from safecli.report.columns import Column

# Both styles embed TrueType (Type 42) fonts in PDF and PS: IEEE/ACM reject Type 3.
_FONTS_42 = {"pdf.fonttype": 42, "ps.fonttype": 42}
STYLES: dict[str, dict[str, Any]] = {
    "screen": {**_FONTS_42},
    # Paper: the figure is scaled to a column (3.3 in) or the full width (7 in), 8–9 pt text.
    "paper": {
        **_FONTS_42,
        "font.size": 8,
        "axes.titlesize": 9,
        "axes.labelsize": 8,
        "xtick.labelsize": 8,
        "ytick.labelsize": 8,
        "legend.fontsize": 8,
        "figure.titlesize": 9,
        "lines.linewidth": 1.0,
        "lines.markersize": 2.5,
        "axes.linewidth": 0.6,
    },
}
COLUMN_IN, FULL_WIDTH_IN = 3.3, 7.0
SCREEN_MAX_IN = 10.0  # the screen style: no wider than a laptop screen shows at 100 %
PAPER_POINTS = (8.0, 9.0)
_style: contextvars.ContextVar[str] = contextvars.ContextVar(
    "safecli_figure_style", default="screen"
)


@contextlib.contextmanager
def style(name: str = "screen"):
    """Figures drawn inside use style ``name`` (rcParams restored afterwards, so a caller's
    own matplotlib settings are untouched)."""
    if name not in STYLES:
        raise KeyError(f"unknown figure style {name!r} (available: {', '.join(STYLES)})")
    token = _style.set(name)
    try:
        with matplotlib.rc_context(STYLES[name]):
            yield
    finally:
        _style.reset(token)


def _fit_to_paper(fig) -> None:
    """Scale to a column or the full page width and clamp every text to 8–9 pt (figure
    code may ask for other sizes explicitly; the paper style has the last word); then fit
    the texts to that width."""
    w, _ = fig.get_size_inches()
    lo, hi = PAPER_POINTS
    for text in fig.findobj(Text):
        text.set_fontsize(min(max(text.get_fontsize(), lo), hi))
    _fit_width(fig, COLUMN_IN if w <= 6.0 else FULL_WIDTH_IN)


def _fit_width(fig, target: float) -> None:
    """Scale ``fig`` to ``target`` inches wide (the aspect kept), wrap axes titles to their
    axes and fold the shared legend into rows until it fits."""
    w, h = fig.get_size_inches()
    fig.set_size_inches(target, h * target / w)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.draw_without_rendering()  # lay out once, so axes widths are the final ones
    for ax in fig.axes:
        width_pt = ax.get_position().width * target * 72
        for title in (ax.title, ax._left_title, ax._right_title):
            if title.get_text():
                chars = max(8, int(width_pt / (0.55 * title.get_fontsize())))
                lines = title.get_text().split("\n")
                title.set_text("\n".join(textwrap.fill(line, chars) for line in lines))
    _fold_legends(fig)


def _fold_legends(fig) -> None:
    """Rebuild each figure legend with fewer columns until it fits the canvas width."""
    if not fig.legends:
        return
    fig.draw_without_rendering()
    renderer = fig._get_renderer()
    for legend in list(fig.legends):
        handles, labels = legend.legend_handles, [t.get_text() for t in legend.get_texts()]
        ncols = legend._ncols
        # A legend's columns are fixed when it is built: rebuild it with fewer until it fits.
        while ncols > 1 and legend.get_window_extent(renderer).width > fig.bbox.width * 0.98:
            ncols -= 1
            legend.remove()
            legend = _figure_legend(fig, handles, labels, ncols)
            fig.draw_without_rendering()
    if fig.get_layout_engine() is None:
        fig.tight_layout()


# Labels, colours and order from the registry tables (safecli/algorithms.py,
# safecli/domains/registry.py), read live: a new row is in every legend and title.
ALGO_LABEL: Mapping[str, str] = Column(ALGORITHMS, lambda spec: spec.label)
ALGO_COLOUR: Mapping[str, str] = Column(ALGORITHMS, lambda spec: spec.colour)
ENV_TITLE: Mapping[str, str] = Column(DOMAINS, lambda spec: spec.title)
FORMATS = ("png", "pdf")
# No creation date in the files: the same database renders the same bytes (a committed
# report can be checked by re-rendering it).
METADATA = {"png": {}, "pdf": {"CreationDate": None}}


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


def kilo(x: float, _pos=None) -> str:
    """Env steps as 25k, 1.5M: short tick labels that never run into each other."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if abs(x) >= 1e3 else f"{x:g}"


def algo_sort_key(algo: str) -> tuple[int, int]:
    """Legend order (an algorithm the table does not know comes last)."""
    return plot_key(algo)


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


def shared_legend(fig, axes, ncol: int | None = None) -> None:
    """One legend for the whole figure, below the panels: each label once, in the order
    the panels first show it (none when no panel has a labelled artist)."""
    seen: dict[str, Any] = {}
    for ax in getattr(axes, "flat", axes):
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, handle)
    if seen:
        _figure_legend(fig, list(seen.values()), list(seen), ncol or min(len(seen), 5))


def _figure_legend(fig, handles, labels, ncol: int):
    return fig.legend(handles, labels, loc="outside lower center", ncol=ncol, frameon=False)


def save(fig, out: Path, name: str) -> list[Path]:
    """Write ``name.png`` and ``name.pdf`` under ``out`` in the current style."""
    out.mkdir(parents=True, exist_ok=True)
    if _style.get() == "paper":
        _fit_to_paper(fig)
    elif fig.get_size_inches()[0] > SCREEN_MAX_IN:
        _fit_width(fig, SCREEN_MAX_IN)
    else:
        _fold_legends(fig)
    files = []
    paper = _style.get() == "paper"
    with matplotlib.rc_context(_FONTS_42):  # TrueType in the PDF whoever calls
        for ext in FORMATS:
            path = out / f"{name}.{ext}"
            dpi = (300 if paper else 150) if ext == "png" else None
            # Paper: the exact column/page width (a tight bbox could grow past it).
            fig.savefig(
                path, dpi=dpi, bbox_inches=None if paper else "tight", metadata=METADATA[ext]
            )
            files.append(path)
    return files
