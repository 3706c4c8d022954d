"""``reports/index.html``: every table and figure on one page, with where the numbers came from.

The page is static and self-contained apart from the images, which it embeds by relative
path (``fig3.png`` beside ``index.html``), so the folder can be moved or served as is.
Below the results it lists the configurations of the runs behind them (one collapsible
block per configuration hash) and their provenance: git commit and dirty flag, package
versions, host and dates, grouped so identical provenance is shown once.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from html import escape
from pathlib import Path

import pandas as pd

from safecli.algorithms import table_key
from safecli.report.plotting import ALGO_LABEL, ENV_TITLE, FigureResult
from safecli.report.stats import MEAN_CI_LABEL, MIN_SEEDS, TOO_FEW
from safecli.report.table1 import flag_notes
from safecli.store.engine import mask_url
from safecli.store.queries import runs_frame

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; padding: 0 1em; max-width: 1300px;
color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .5em 0 1em; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: .92em; max-width: 95ch; }
.note { color: #444; background: #f4f6f8; border-left: 3px solid #9ab; padding: .15em .5em;
margin: .2em 0; font-size: .9em; }
.note.problem { color: #a33; background: #fbeeee; border-left-color: #c55; }
.partial { color: #a60; } details { margin: .3em 0; } pre { background: #f7f7f7;
padding: .6em; overflow-x: auto; font-size: .85em; } .muted { color: #777; }
.scroll { overflow-x: auto; max-width: 100%; } nav.toc { font-size: .92em; }
nav.toc ol { columns: 2; max-width: 70ch; } td details summary { cursor: pointer; }
@media (max-width: 700px) { body { margin: 1em .6em; } nav.toc ol { columns: 1; } }
"""
# A note is shown in red only when it reports a problem; "no data yet" notes are neutral.
PROBLEM_WORDS = ("error", "fail", "missing", "cannot")


def _note(text: str) -> str:
    problem = any(w in text.lower() for w in PROBLEM_WORDS)
    return f"<div class='note{' problem' if problem else ''}'>{escape(text)}</div>"


def _scroll(html: str) -> str:
    """Wide tables scroll sideways inside the page instead of widening it."""
    return f"<div class='scroll'>{html}</div>"


def _seed_intervals(r) -> str:
    """Per-seed Wilson 95 % intervals of the unsafe %, folded away until asked for."""
    intervals = getattr(r, "unsafe_wilson_per_seed", None) or []
    if not intervals:
        return "—"
    items = "".join(f"<li>[{lo:.2f}, {hi:.2f}]</li>" for lo, hi in intervals)
    return f"<details><summary>{len(intervals)} seeds</summary><ol start='0'>{items}</ol></details>"


def _fmt(value, digits: int) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "—"
    return f"{value:.{digits}f}"


def _interval(mean, ci, digits: int, seeds: int | None = None) -> str:
    if ci is None or mean is None or (isinstance(mean, float) and mean != mean):
        few = seeds is not None and seeds < MIN_SEEDS and _fmt(mean, digits) != "—"
        return _fmt(mean, digits) + (f" <span class='muted'>({TOO_FEW})</span>" if few else "")
    lo, hi = _fmt(ci[0], digits), _fmt(ci[1], digits)
    return f"{_fmt(mean, digits)} <span class='muted'>[{lo}, {hi}]</span>"


def table1_html(df: pd.DataFrame) -> str:
    """Table 1 as one HTML table per preset: a row per domain × algorithm."""
    if df.empty:
        return "<p class='note'>Table 1: no runs in this database yet.</p>"
    parts = []
    for preset, p in df.groupby("preset", sort=False):
        parts.append(f"<h3>preset <code>{escape(str(preset))}</code></h3>")
        parts += [f"<p class='note'><b>{escape(n)}</b></p>" for n in flag_notes(preset, p)]
        rows = [
            "<table><tr><th class='l'>domain</th><th class='l'>algorithm</th>"
            "<th>θ</th><th>return [95 % t CI]</th><th>unsafe %, mean of seeds [95 % t CI]</th>"
            "<th>seeds</th><th>episodes</th><th class='l'>unsafe % per seed (Wilson)</th></tr>"
        ]
        best = _best_cells(p)
        for r in p.itertuples():
            theta = "—" if r.theta is None or r.theta != r.theta else f"{r.theta:g}"
            partial = " <span class='partial'>(partial)</span>" if r.partial else ""
            ret = _interval(r.return_mean, r.return_ci, 3, r.seeds)
            uns = _interval(r.unsafe_pct, r.unsafe_ci, 2, r.seeds)
            if (r.env, r.algo, "return") in best:
                ret = f"<b>{ret}</b>"
            if (r.env, r.algo, "unsafe") in best:
                uns = f"<b>{uns}</b>"
            rows.append(
                f"<tr><td class='l'>{escape(ENV_TITLE.get(r.env, r.env))}</td>"
                f"<td class='l'>{escape(ALGO_LABEL.get(r.algo, r.algo))}{partial}</td>"
                f"<td>{theta}</td><td>{ret}</td><td>{uns}</td>"
                f"<td>{r.seeds}/{r.seeds_planned}</td><td>{r.episodes}</td>"
                f"<td class='l'>{_seed_intervals(r)}</td></tr>"
            )
        rows.append("</table>")
        parts.append(_scroll("".join(rows)))
    parts.append(
        f"<p class='muted'>Mean over seeds with a {MEAN_CI_LABEL}. Return: discounted. "
        "Unsafe %: mean over seeds of per-seed rates (unsafe episodes over episodes not "
        "started in a terminal region). Partial: not every planned seed has finished, or "
        "fewer final episodes than configured. Bold: the best complete cell of the domain, as "
        "in table1.md. Per seed: each seed's Wilson 95 % interval of its unsafe %.</p>"
    )
    return "\n".join(parts)


def _best_cells(p: pd.DataFrame) -> set[tuple[str, str, str]]:
    """(env, algo, column) of the best complete cell per domain: highest return, lowest
    unsafe % (the rule of table1.md's bold)."""
    best = set()
    for env, g in p.groupby("env", sort=False):
        done = g[~g["partial"] & g["return_mean"].notna()]
        if done.empty:
            continue
        for r in done[done["return_mean"] == done["return_mean"].max()].itertuples():
            best.add((env, r.algo, "return"))
        uns = done[done["unsafe_pct"].notna()]
        if not uns.empty:
            for r in uns[uns["unsafe_pct"] == uns["unsafe_pct"].min()].itertuples():
                best.add((env, r.algo, "unsafe"))
    return best


def figure_html(result: FigureResult) -> str:
    """One figure: the PNG (linked to its PDF), caption, notes and its runs."""
    png = next((f for f in result.files if f.suffix == ".png"), None)
    pdf = next((f for f in result.files if f.suffix == ".pdf"), None)
    others = [f for f in result.files if f.suffix not in (".png", ".pdf")]
    img = f"<img src='{escape(png.name)}' alt='{escape(result.name)}'>" if png else ""
    if pdf is not None:
        img = f"<a href='{escape(pdf.name)}'>{img}</a>"
    notes = "".join(_note(n) for n in result.notes)
    links = " ".join(f"<a href='{escape(f.name)}'>{escape(f.name)}</a>" for f in others)
    runs = ""
    if result.run_ids:
        runs = f"<div class='muted'>runs behind it: {', '.join(map(str, result.run_ids))}</div>"
    number = result.name.removeprefix("fig")
    title = f"Figure {number}" if result.name.startswith("fig") else result.name.capitalize()
    return (
        f"<figure id='{escape(result.name)}'>{img}<figcaption><b>{escape(title)}."
        f"</b> {escape(result.caption)} {links}{notes}{runs}</figcaption></figure>"
    )


def configurations_html(runs: pd.DataFrame, used: set[int]) -> str:
    """One collapsible block per configuration hash among the runs in ``used``."""
    sub = runs[runs["run_id"].isin(used)] if used else runs.iloc[0:0]
    if sub.empty:
        return "<p class='muted'>No runs behind these reports.</p>"
    blocks = []
    groups = sorted(
        sub.groupby("config_hash"),
        key=lambda kv: (
            kv[1]["env"].iloc[0],
            table_key(kv[1]["algo"].iloc[0]),
            -1.0 if pd.isna(kv[1]["theta"].iloc[0]) else float(kv[1]["theta"].iloc[0]),
        ),
    )
    for config_hash, g in groups:
        first = g.iloc[0]
        theta = "" if pd.isna(first["theta"]) else f", θ = {first['theta']:g}"
        status = ", ".join(f"{k} {v}" for k, v in g["status"].value_counts().items())
        try:
            pretty = json.dumps(json.loads(first["config_json"]), indent=2, sort_keys=True)
        except (TypeError, ValueError):
            pretty = str(first["config_json"])
        summary = (
            f"{ENV_TITLE.get(first['env'], first['env'])} / "
            f"{ALGO_LABEL.get(first['algo'], first['algo'])}{theta} — preset "
            f"{first['preset']}, seeds {sorted(int(s) for s in g['seed'])} ({status}), "
            f"config {config_hash}"
        )
        blocks.append(
            f"<details><summary>{escape(summary)}</summary><pre>{escape(pretty)}</pre></details>"
        )
    return "\n".join(blocks)


def provenance_html(runs: pd.DataFrame, used: set[int]) -> str:
    """Runs grouped by identical provenance (commit, dirty flag, versions, host)."""
    sub = runs[runs["run_id"].isin(used)] if used else runs.iloc[0:0]
    if sub.empty:
        return "<p class='muted'>No runs behind these reports.</p>"
    sub = sub.assign(_versions=sub["versions_json"].fillna("{}"))
    rows = [
        "<table><tr><th class='l'>git commit</th><th>dirty</th><th class='l'>host</th>"
        "<th class='l'>versions</th><th>runs</th><th class='l'>started</th>"
        "<th class='l'>finished</th></tr>"
    ]
    keys = ["git_commit", "git_dirty", "host", "_versions"]
    for (commit, dirty, host, versions), g in sub.groupby(keys, dropna=False):
        try:
            v = json.loads(versions)
            vtext = ", ".join(f"{k} {val}" for k, val in sorted(v.items()))
        except (TypeError, ValueError):
            vtext = str(versions)
        dirty_s = "?" if dirty is None or dirty != dirty else ("yes" if dirty else "no")
        rows.append(
            f"<tr><td class='l'><code>{escape(str(commit or '?'))}</code></td><td>{dirty_s}</td>"
            f"<td class='l'>{escape(str(host or '?'))}</td><td class='l'>{escape(vtext)}</td>"
            f"<td>{len(g)}</td><td class='l'>{_when(g['started_at'].min())}</td>"
            f"<td class='l'>{_when(g['finished_at'].max())}</td></tr>"
        )
    rows.append("</table>")
    rows = [_scroll("".join(rows))]
    detail = sub[
        [
            "run_id",
            "env",
            "algo",
            "theta",
            "seed",
            "status",
            "git_commit",
            "git_dirty",
            "host",
            "started_at",
            "finished_at",
            "wall_seconds",
        ]
    ]
    rows.append(
        "<details><summary>every run</summary>"
        + _scroll(_run_table(detail).to_html(index=False, na_rep="—", border=0, escape=True))
        + "</details>"
    )
    return "\n".join(rows)


def _run_table(detail: pd.DataFrame) -> pd.DataFrame:
    """The run list as a reader wants it: minutes not microseconds, θ as a number or —,
    yes/no for the dirty flag, wall time in seconds."""
    out = detail.copy()
    for col in ("started_at", "finished_at"):
        out[col] = [_when(v, html=False) for v in out[col]]
    out["theta"] = ["—" if t is None or t != t else f"{t:g}" for t in out["theta"]]
    out["git_dirty"] = [
        "?" if d is None or d != d else ("yes" if d else "no") for d in out["git_dirty"]
    ]
    out["wall_seconds"] = [
        "—" if w is None or w != w else f"{w:.0f} s" for w in out["wall_seconds"]
    ]
    out["git_commit"] = [str(c)[:10] if c else "?" for c in out["git_commit"]]
    return out.rename(
        columns={
            "run_id": "run",
            "theta": "θ",
            "git_commit": "commit",
            "git_dirty": "dirty",
            "started_at": "started",
            "finished_at": "finished",
            "wall_seconds": "wall",
        }
    )


def _when(value, html: bool = True) -> str:
    if value is None or pd.isna(value):
        return "—"
    text = pd.Timestamp(value).strftime("%Y-%m-%d %H:%M UTC")
    return escape(text) if html else text


def _toc(figures: list[FigureResult]) -> str:
    items = ["<li><a href='#table1'>Table 1</a></li>"]
    items += [
        f"<li><a href='#{escape(r.name)}'>Figure {escape(r.name.removeprefix('fig'))}</a></li>"
        for r in figures
    ]
    items += [
        "<li><a href='#configuration'>Configuration</a></li>",
        "<li><a href='#provenance'>Provenance</a></li>",
    ]
    return f"<nav class='toc'><b>Contents</b><ol>{''.join(items)}</ol></nav>"


def write_index(
    out: Path,
    engine,
    table: pd.DataFrame,
    table_files: list[Path],
    figures: list[FigureResult],
) -> Path:
    """Write ``out/index.html`` with Table 1, every figure, configurations and provenance."""
    runs = runs_frame(engine, with_config=True)
    used: set[int] = set()
    for r in figures:
        used.update(r.run_ids)
    if not table.empty and "run_ids" in table:
        for ids in table["run_ids"]:
            used.update(ids)
    from safecli.core.provenance import collect

    here = collect()
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    table_links = " ".join(f"<a href='{escape(f.name)}'>{escape(f.name)}</a>" for f in table_files)
    body = [
        "<h1>safecli reports: safe-reachability masked RL</h1>",
        f"<p class='muted'>Generated {now} from <code>{escape(mask_url(str(engine.url)))}</code>"
        f" by safecli {escape(str(here['versions'].get('safecli')))} at commit "
        f"<code>{escape(str(here['git_commit']))}</code>"
        f"{' (dirty)' if here['git_dirty'] else ''}; {len(runs)} runs in the database.</p>",
        _toc(figures),
        "<h2 id='table1'>Table 1</h2>",
        "<p>Average accumulated (discounted) reward and percentage of trajectories ending in "
        f"unsafe states in the final evaluation. {table_links}</p>",
        table1_html(table),
        "<h2 id='figures'>Figures</h2>",
        *(figure_html(r) for r in figures),
        "<h2 id='configuration'>Configuration of the runs behind these reports</h2>",
        configurations_html(runs, used) if not runs.empty else "<p class='muted'>No runs.</p>",
        "<h2 id='provenance'>Provenance</h2>",
        provenance_html(runs, used) if not runs.empty else "<p class='muted'>No runs.</p>",
    ]
    page = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        "<title>safecli reports</title><style>"
        + STYLE
        + "</style></head><body>"
        + "\n".join(body)
        + "</body></html>\n"
    )
    path = out / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
