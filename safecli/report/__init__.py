"""Reports: the paper's Table 1 and figures, rendered from database queries only."""

from __future__ import annotations

from pathlib import Path

from safecli.report import table1

TABLE_WRITERS = {"md": table1.to_markdown, "csv": table1.to_csv, "json": table1.to_json,
                 "tex": table1.to_latex}
EXT = {"md": "md", "csv": "csv", "json": "json", "tex": "tex"}


def render(name: str, engine, out: Path, formats: list[str] | None = None) -> str:
    """Write report ``name`` under ``out``; return what should be printed."""
    if name == "table1":
        df = table1.table1_frame(engine)
        formats = formats or ["md"]
        out.mkdir(parents=True, exist_ok=True)
        for f in formats:
            (out / f"table1.{EXT[f]}").write_text(TABLE_WRITERS[f](df))
        return TABLE_WRITERS[formats[0]](df)
    raise KeyError(f"unknown report {name!r} (available: table1)")
