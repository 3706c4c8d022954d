"""Paper-ready figures: TrueType fonts in the PDF, the paper style's widths and sizes."""

from __future__ import annotations

import re

import matplotlib
import pytest
from matplotlib.text import Text

from safecli.report import plotting
from safecli.report.fig_mask import figure1


def _pdf_size_in(path) -> tuple[float, float]:
    box = re.search(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)", path.read_bytes())
    return float(box.group(1)) / 72, float(box.group(2)) / 72


@pytest.mark.parametrize("style", ["screen", "paper"])
def test_pdf_embeds_truetype_not_type3(tmp_path, style):
    with plotting.style(style):
        result = figure1(tmp_path)
    pdf = next(f for f in result.files if f.suffix == ".pdf").read_bytes()
    assert b"/Type3" not in pdf and b"/FontFile2" in pdf


def test_paper_style_width_and_text_sizes(tmp_path, monkeypatch):
    sizes: list[float] = []
    real_save = plotting.Figure.savefig

    def spy(fig, *a, **k):
        sizes.extend(t.get_fontsize() for t in fig.findobj(Text) if t.get_text())
        return real_save(fig, *a, **k)

    monkeypatch.setattr(plotting.Figure, "savefig", spy)
    before = dict(matplotlib.rcParams)
    with plotting.style("paper"):
        result = figure1(tmp_path)
    assert dict(matplotlib.rcParams) == before  # the caller's settings are restored
    width, _ = _pdf_size_in(next(f for f in result.files if f.suffix == ".pdf"))
    assert abs(width - plotting.FULL_WIDTH_IN) < 0.01 or abs(width - plotting.COLUMN_IN) < 0.01
    assert sizes and all(8.0 <= s <= 9.0 for s in sizes), sorted(set(sizes))


def test_unknown_style():
    with pytest.raises(KeyError, match="unknown figure style"), plotting.style("poster"):
        pass


def test_shared_legend_is_one_per_figure():
    fig, axes = plotting.new_figure(1, 2, 6, 3, layout="constrained")
    for ax in axes[0]:
        ax.plot([0, 1], [0, 1], label="DQN")
        ax.plot([0, 1], [1, 0], label="Two-DQN")
    plotting.shared_legend(fig, axes)
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in axes[0])
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["DQN", "Two-DQN"]
