"""Drawing helpers shared by the domains' ``render()`` (matplotlib, Agg, RGB arrays).

An Agg canvas is attached to each figure directly (no pyplot), so rendering never
switches the caller's matplotlib backend.
"""

from __future__ import annotations

import numpy as np


def figure_to_rgb(fig) -> np.ndarray:
    """Render a matplotlib figure to an ``uint8[H, W, 3]`` array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def new_axes(size: float = 4.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size, size), dpi=100)
    return fig, fig.subplots()


def add_legend(ax, entries: list[tuple[str, str, str]], **kwargs) -> None:
    """A legend of what a frame's colours mean (`safecli watch`'s GIFs, `env.render()`):
    ``entries`` are (label, colour, kind) with kind "patch" (an area), "line" or a
    matplotlib marker such as "s" or "o"."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = []
    for label, colour, kind in entries:
        if kind == "patch":
            handles.append(Patch(color=colour, label=label))
        elif kind == "line":
            handles.append(Line2D([], [], color=colour, lw=2, label=label))
        else:
            handles.append(Line2D([], [], color=colour, marker=kind, ls="", label=label))
    ax.legend(
        handles=handles, fontsize=6, loc=kwargs.pop("loc", "upper right"), framealpha=0.85,
        **kwargs,
    )  # fmt: skip
