"""Layout check of a drawn figure: no two texts overlap and every text lies on the canvas.

Boxes come from matplotlib's own renderer (``Text.get_window_extent``) after a full layout
pass, so they are the boxes the saved file shows. Tick labels count only for the ticks
the axis actually draws; a text drawn with ``wrap=True`` counts as wrapped.
"""

from __future__ import annotations

from dataclasses import dataclass

from matplotlib.text import Text
from matplotlib.transforms import Bbox

SLACK_PX = 1.0  # a text may touch the canvas edge by this much (anti-aliasing, rounding)
GAP_PT = 1.0  # two texts closer than this read as one ("20k40k")


@dataclass(frozen=True)
class Box:
    what: str
    bbox: Bbox


def _axes_texts(ax) -> list[tuple[str, Text]]:
    """The texts an axes draws: titles and its own texts always, the axis decorations only
    while its axis is on (``set_axis_off`` hides those, not the titles)."""
    name = ax.get_title() or ax.get_label() or "axes"
    texts = [("title", ax.title), ("left title", ax._left_title)]
    texts += [("right title", ax._right_title)] + [("text", t) for t in ax.texts]
    if ax.get_legend() is not None:
        texts += _legend_texts(ax.get_legend())
    if not ax.axison:
        return [(f"{name!r} {kind}", t) for kind, t in texts]
    texts += [
        ("x label", ax.xaxis.label),
        ("y label", ax.yaxis.label),
        ("x offset", ax.xaxis.offsetText),
        ("y offset", ax.yaxis.offsetText),
    ]
    for axis, which in ((ax.xaxis, "x"), (ax.yaxis, "y")):
        if not axis.get_visible():
            continue
        for tick in axis._update_ticks():  # the ticks inside the view, the ones drawn
            texts += [(f"{which} tick", tick.label1), (f"{which} tick", tick.label2)]
    return [(f"{name!r} {kind}", t) for kind, t in texts]


def _legend_texts(legend) -> list[tuple[str, Text]]:
    texts = [("legend", t) for t in legend.get_texts()]
    return texts + [("legend title", legend.get_title())]


def _shown(t: Text) -> bool:
    return t.get_visible() and bool(t.get_text().strip()) and t.get_alpha() != 0


def text_boxes(fig) -> list[Box]:
    """Every shown text of ``fig`` with its box in display pixels (lays the figure out)."""
    fig.draw_without_rendering()
    renderer = fig._get_renderer()  # the canvas's renderer (a bare Figure has no get_renderer)
    found: list[tuple[str, Text]] = []
    for ax in fig.axes:
        if ax.get_visible():
            found += _axes_texts(ax)
    for legend in fig.legends:
        found += [(f"figure {k}", t) for k, t in _legend_texts(legend)]
    found += [("figure text", t) for t in fig.texts]
    for attr in ("_suptitle", "_supxlabel", "_supylabel"):
        if getattr(fig, attr, None) is not None:
            found.append((f"figure {attr.strip('_')}", getattr(fig, attr)))
    boxes, seen = [], set()
    for what, t in found:
        if id(t) in seen or not _shown(t):
            continue
        seen.add(id(t))
        if t.get_wrap():
            with t._cm_set(text=t._get_wrapped_text()):
                bbox = t.get_window_extent(renderer)
        else:
            bbox = t.get_window_extent(renderer)
        boxes.append(Box(f"{what} {t.get_text()!r}", bbox))
    return boxes


def layout_problems(fig) -> list[str]:
    """What is wrong with ``fig``'s layout, one line each (empty: nothing)."""
    boxes = text_boxes(fig)
    canvas = fig.bbox
    problems = []
    for b in boxes:
        x0, y0, x1, y1 = b.bbox.extents
        if (
            x0 < canvas.x0 - SLACK_PX
            or y0 < canvas.y0 - SLACK_PX
            or x1 > canvas.x1 + SLACK_PX
            or y1 > canvas.y1 + SLACK_PX
        ):
            problems.append(f"outside the canvas: {b.what}")
    gap = GAP_PT * fig.dpi / 72
    for i, a in enumerate(boxes):
        grown = a.bbox.padded(gap)  # overlaps() counts a shared edge, so pad by the gap only
        for b in boxes[i + 1 :]:
            if grown.overlaps(b.bbox):
                problems.append(f"overlap: {a.what} and {b.what}")
    return problems
