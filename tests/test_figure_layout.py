"""Every figure × style lays out cleanly: no two texts overlap, nothing leaves the canvas,
and the figure fits its page (paper: a column or the full width; screen: ≤ 10 in).

The figures are drawn from the tiny trained database of ``test_reports`` (Table 1, the
training curves, the θ sweep, the Continuum mask), the hand-made benchmark database of
``test_report_benchmark`` and a hand-made mask report; the check runs on the figure as
``save`` hands it to ``savefig`` (after the paper style's fitting), with the renderer's
own text boxes (``safecli.report.layout``).
"""

from __future__ import annotations

import pytest
from matplotlib.figure import Figure

from safecli.report import plotting, render_figure
from safecli.report.layout import layout_problems
from tests.test_report_benchmark import engine as bench_engine  # noqa: F401  (fixture)
from tests.test_reports import FIGURES, quick_db, store_dir  # noqa: F401  (fixtures)

STYLES = tuple(plotting.STYLES)


@pytest.fixture
def checked(monkeypatch):
    """Figure name → (width in inches, layout problems) for every figure saved; nothing is
    written (the layout, not the file, is under test)."""
    seen: dict[str, tuple[float, list[str]]] = {}

    def check_instead_of_saving(fig, path, *args, **kwargs):
        seen.setdefault(path.stem, (float(fig.get_size_inches()[0]), layout_problems(fig)))

    monkeypatch.setattr(Figure, "savefig", check_instead_of_saving)
    return seen


def _assert_clean(seen: dict, name: str, style: str) -> None:
    width, problems = seen[name]
    assert not problems, f"{name} ({style}):\n" + "\n".join(problems)
    if style == "paper":
        assert min(abs(width - w) for w in (plotting.COLUMN_IN, plotting.FULL_WIDTH_IN)) < 0.01
    else:
        assert width <= plotting.SCREEN_MAX_IN + 0.01, f"{name} is {width:.1f} in wide"


@pytest.fixture
def tiny_engine(quick_db):  # noqa: F811
    from safecli.store.engine import make_engine

    e = make_engine(quick_db, create=False)
    yield e
    e.dispose()


@pytest.mark.parametrize("style", STYLES)
@pytest.mark.parametrize("name", FIGURES)
def test_paper_figure_layout(tiny_engine, tmp_path, checked, name, style):
    with plotting.style(style):
        render_figure(name, tiny_engine, tmp_path)
    _assert_clean(checked, name, style)


@pytest.mark.parametrize("style", STYLES)
def test_aggregate_figure_layout(tiny_engine, tmp_path, checked, style):
    from safecli.report.aggregate import profile_figure
    from safecli.report.table1 import table1_frame

    with plotting.style(style):
        profile_figure(table1_frame(tiny_engine), tmp_path)
    _assert_clean(checked, "aggregate", style)


@pytest.mark.parametrize("style", STYLES)
def test_benchmark_figure_layout(bench_engine, tmp_path, checked, style):  # noqa: F811
    from safecli.report import benchmark as bm

    _, df = bm.seed_frame(bench_engine)
    with plotting.style(style):
        bm.pareto_figure(bm.variant_table(df), tmp_path)
    _assert_clean(checked, "benchmark", style)


def _mask_report() -> list[dict]:
    rows = [
        {"mean_p_learned": p, "success_rate": s, "wilson_lo": s - 0.05, "wilson_hi": s + 0.01,
         "unsafe_rate": 1 - s}
        for p, s in ((0.9, 0.85), (0.99, 0.97), (0.999, 0.99))
    ]  # fmt: skip
    return [
        {"env": env, "algo": algo, "theta": 0.99, "pooled": {"calibration": rows}}
        for env in ("continuum", "urban")
        for algo in ("two-dqn", "joint-dqn")
    ]


@pytest.mark.parametrize("style", STYLES)
def test_mask_calibration_figure_layout(tmp_path, checked, style):
    from safecli.report.fig_calibration import calibration_figure

    with plotting.style(style):
        calibration_figure(_mask_report(), tmp_path)
    _assert_clean(checked, "mask_calibration", style)


def test_the_check_finds_overlapping_and_clipped_texts():
    fig = Figure(figsize=(3, 2))
    ax = fig.add_subplot()
    ax.text(0.5, 0.5, "one", transform=ax.transAxes)
    ax.text(0.5, 0.5, "two", transform=ax.transAxes)
    ax.set_title("a title far too long to fit on a three-inch canvas at any usual size")
    problems = layout_problems(fig)
    assert any(p.startswith("overlap") and "'one'" in p and "'two'" in p for p in problems)
    assert any(p.startswith("outside the canvas") and "title" in p for p in problems)
