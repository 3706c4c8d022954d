"""Table 1 for a terminal: a rich table, one row per domain × algorithm.

The same numbers as ``table1.md`` (safecli.report.table1): mean over seeds with its
interval, best complete cell of a domain in bold, partial cells marked; the learners
that are not competitors (the algorithm table's `in_table1`) in a note below, as in the Markdown.
Printed by ``safecli report table1`` when stdout is a terminal; piped, or with
``--format md``, the Markdown is printed instead.
"""

from __future__ import annotations

import pandas as pd
from rich.console import Console
from rich.table import Table

from safecli.algorithms import in_table1
from safecli.report import table1 as t1
from safecli.report.names import domain_title, label
from safecli.report.stats import MEAN_CI_LABEL


def rich_tables(df: pd.DataFrame) -> list[Table | str]:
    """One rich table per preset, each followed by its notes (plain strings)."""
    if df.empty:
        return ["Table 1: no finished runs in this database yet."]
    out: list[Table | str] = []
    for preset, p in df.groupby("preset", sort=False):
        aside = p[~p["algo"].map(in_table1)]
        p = p[p["algo"].map(in_table1)]
        best = t1.DEPLOY_TITLE.get(p["deploy"].iloc[0], "")
        table = Table(title=f"Table 1 — preset {preset}{best}")
        for col in ("domain", "algorithm", "θ", "return", "unsafe %", "seeds×episodes"):
            table.add_column(col, justify="left" if col in ("domain", "algorithm") else "right")
        for env, g in p.groupby("env", sort=False):
            complete = [r for r in g.itertuples() if not r.partial and t1._has(r.return_mean)]
            best_ret = max((r.return_mean for r in complete), default=None)
            best_uns = min((r.unsafe_pct for r in complete if t1._has(r.unsafe_pct)), default=None)
            for k, r in enumerate(g.itertuples()):
                ret = t1._fmt(r.return_mean, r.return_ci, 3, r.seeds)
                uns = t1._fmt(r.unsafe_pct, r.unsafe_ci, 2, r.seeds)
                if not r.partial and best_ret is not None and r.return_mean == best_ret:
                    ret = f"[bold]{ret}[/]"
                if not r.partial and best_uns is not None and r.unsafe_pct == best_uns:
                    uns = f"[bold]{uns}[/]"
                table.add_row(
                    domain_title(env) if k == 0 else "",
                    label(r.algo) + (" (partial)" if r.partial else ""),
                    f"{r.theta:g}" if t1._has(r.theta) else "-",
                    ret,
                    uns,
                    f"{r.seeds}×{r.episodes // max(1, r.seeds)}",
                    end_section=k == len(g) - 1,
                )
        out.append(table)
        out += [f"[bold]{note}[/]" for note in t1.flag_notes(preset, p)]
        if not aside.empty:
            out.append(t1.aside_note(aside))
    out.append(
        f"Mean over seeds [{MEAN_CI_LABEL}]. Bold: best complete cell of the domain. "
        "--format md|csv|json|tex for the files; json adds the paired comparisons with DQN."
    )
    return out


def print_table1(engine, console: Console, deploy: str = "last") -> None:
    for item in rich_tables(t1.table1_frame(engine, deploy)):
        console.print(item, markup=not isinstance(item, str))
