"""Reports: the paper's Table 1 and figures, rendered from database queries only.

``render(name, engine, out, formats)`` is what ``safecli report NAME`` calls. Names:
``table1`` (``formats`` picks md/csv/json/tex, default md, and the first one is printed),
``fig1``–``fig7`` (always PNG and PDF; Figure 5 also ``fig5.json``),
``aggregate`` (IQMs over domains, performance profiles, probability of improvement:
``aggregate.md``/``.json``/``.png``/``.pdf``), ``claims`` (a verdict per claim of the paper:
``claims.md``/``.json``), ``goals`` (the learned-mask goals per preset, on all and on
held-out seeds: ``goals.md``/``.json``), ``vs-paper`` (the paper's Table 1 beside ours:
``vs_paper.md``/``.json``), and ``all`` (everything plus ``index.html``).
Every report also runs on an empty database: tables say there is nothing yet, and figures are still
written, each empty panel carrying a note that says why (one rule everywhere, so
``index.html`` never points at a missing file).
"""

from __future__ import annotations

from pathlib import Path

from safecli.report import table1
from safecli.report.plotting import FigureResult
from safecli.store.paths import results_dir_of

TABLE_WRITERS = {
    "md": table1.to_markdown,
    "csv": table1.to_csv,
    "json": table1.to_json,
    "tex": table1.to_latex,
}
EXT = {"md": "md", "csv": "csv", "json": "json", "tex": "tex"}
FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7")
STATS_REPORTS = ("aggregate", "claims", "goals", "vs-paper")
REPORTS = ("table1", *FIGURES, *STATS_REPORTS, "all", "benchmark")  # benchmark: not in all


def render_figure(name: str, engine, out: Path) -> FigureResult:
    """Draw one figure by name; return what it wrote."""
    if name == "fig1":
        from safecli.report.fig_mask import figure1

        return figure1(out)
    if name == "fig2":
        from safecli.report.fig_domains import figure2

        return figure2(out)
    if name == "fig3":
        from safecli.report.fig_training import figure3

        return figure3(engine, out)
    if name == "fig4":
        from safecli.report.fig_training import figure4

        return figure4(engine, out)
    if name == "fig5":
        from safecli.report.fig_continuum import figure5

        return figure5(engine, out, results_dir_of(engine))
    if name == "fig6":
        from safecli.report.fig_schedules import figure6

        return figure6(engine, out)
    if name == "fig7":
        from safecli.report.fig_theta import figure7

        return figure7(engine, out)
    raise KeyError(f"unknown report {name!r} (available: {', '.join(REPORTS)})")


def write_table1(
    engine, out: Path, formats: list[str], deploy: str = "last"
) -> tuple[str, list[Path], object]:
    """Write Table 1 in every format; return (text of the first format, files, frame).
    ``deploy="best"``: the best checkpoint's numbers, written as ``table1_best.*``;
    ``deploy="rule"``: under the presets' deploy rules, as ``table1_rule.*``."""
    df = table1.table1_frame(engine, deploy)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    stem = "table1" if deploy == "last" else f"table1_{deploy}"
    for f in formats:
        path = out / f"{stem}.{EXT[f]}"
        path.write_text(TABLE_WRITERS[f](df))
        files.append(path)
    return TABLE_WRITERS[formats[0]](df), files, df


def render_stats(name: str, engine, out: Path, df) -> tuple[str, str, FigureResult | None]:
    """Write ``aggregate``, ``claims`` or ``goals`` from a Table 1 frame; return (text, a
    line naming the files, the performance-profile figure of ``aggregate``)."""
    if name == "aggregate":
        from safecli.report.aggregate import write_aggregate

        text, files, fig = write_aggregate(df, out)
        return text, f"aggregate: wrote {', '.join(map(str, files))}", fig
    if name == "goals":
        from safecli.report.goals import write_goals

        text, files = write_goals(engine, out)
        return text, f"goals: wrote {', '.join(map(str, files))}", None
    if name == "vs-paper":
        from safecli.report.vs_paper import write_vs_paper

        text, files = write_vs_paper(df, out)
        return text, f"vs-paper: wrote {', '.join(map(str, files))}", None
    from safecli.report.claims import write_claims

    text, files = write_claims(engine, df, out)
    return text, f"claims: wrote {', '.join(map(str, files))}", None


def render(
    name: str,
    engine,
    out: Path,
    formats: list[str] | None = None,
    deploy: str = "last",
    config: Path | None = None,
) -> str:
    """Write report ``name`` under ``out``; return what should be printed. ``config``: the
    experiments file ``benchmark`` re-plans its preset from (each method's own settings)."""
    out = Path(out)
    formats = formats or ["md"]
    if name == "table1":
        return write_table1(engine, out, formats, deploy)[0]
    if name in FIGURES:
        return render_figure(name, engine, out).message()
    if name in STATS_REPORTS:
        text, files, fig = render_stats(name, engine, out, table1.table1_frame(engine))
        return "\n".join([text, "", files] + ([fig.message()] if fig else []))
    if name == "benchmark":  # every method and swept value (report.benchmark)
        from safecli.report.benchmark import write_benchmark

        text, files = write_benchmark(engine, out, config)
        return "\n".join([text, "", "benchmark: wrote " + ", ".join(map(str, files))])
    if name == "all":
        from safecli.report.html import write_index

        text, table_files, df = write_table1(engine, out, formats)
        results = [render_figure(f, engine, out) for f in FIGURES]
        made = [render_stats(n, engine, out, df) for n in STATS_REPORTS]
        results += [fig for _, _, fig in made if fig is not None]
        stats_lines = [line for _, line, _ in made]
        index = write_index(out, engine, df, table_files, results)
        lines = [text, "", "table1: wrote " + ", ".join(map(str, table_files))]
        lines += [r.message() for r in results] + stats_lines
        lines.append(f"index: wrote {index}")
        return "\n".join(lines)
    raise KeyError(f"unknown report {name!r} (available: {', '.join(REPORTS)})")
