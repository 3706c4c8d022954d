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


def continuum_frame(path: np.ndarray, ax=None) -> np.ndarray | None:
    """Continuum World: the four discs (red unsafe, blue goal) and the agent's path."""
    from matplotlib.patches import Circle

    from safecli.domains.continuum import DISC_CENTRES, DISC_RADIUS, DISC_REWARDS, WORLD

    own = ax is None
    if own:
        fig, ax = new_axes()
    colours = {-10.0: "darkred", -5.0: "orange", 10.0: "navy", 3.0: "lightskyblue"}
    for centre, reward in zip(DISC_CENTRES, DISC_REWARDS, strict=True):
        ax.add_patch(Circle(centre, DISC_RADIUS, color=colours[float(reward)]))
        ax.annotate(f"{reward:+g}", centre, ha="center", va="center", fontsize=7, color="w")
    if len(path):
        ax.plot(path[:, 0], path[:, 1], "-", color="grey", lw=1)
        ax.plot(path[-1, 0], path[-1, 1], "o", color="black", ms=6)
    ax.set_xlim(0, WORLD)
    ax.set_ylim(0, WORLD)
    ax.set_aspect("equal")
    ax.set_title("Continuum World")
    return figure_to_rgb(ax.figure) if own else None
