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
