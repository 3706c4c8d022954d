"""``safecli export``: every metric row with its run's labels, for tools outside safecli.

- ``csv`` / ``parquet``: one file, ``metrics.csv`` / ``metrics.parquet``, one row per
  (run, step, phase) with the metric fields and the run's env, algo, θ, seed, preset,
  status, config hash and its stored settings (``config_json``);
- ``tensorboard``: one event-file directory per run, ``<env>/<algo>[-theta<θ>]/seed<S>-run<ID>``
  (so TensorBoard's run selector groups seeds of one cell), scalars ``<phase>/<metric>``
  at the env step, with the unsafe and goal shares as percentages of decided episodes.

Every export is written as reports are (`safecli.report.output.Staged`): in full in a
temporary folder beside ``out``, then renamed into place, so a full disk or a kill leaves
the previous export (or none), never a truncated ``metrics.csv``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pandas as pd

FORMATS = ("csv", "parquet", "tensorboard")
# Scalars written to TensorBoard per metric row (besides the derived percentages).
SCALARS = ("return_mean", "return_std", "steps_mean", "mask_fallback_rate", "episodes")
# The optional packages each format needs (the `export` extra), checked before writing.
NEEDS = {"parquet": "pyarrow", "tensorboard": "tensorboard"}


def require(fmt: str) -> None:
    """Refuse, in one line, a format whose optional package is not installed."""
    from safecli.validation import BadInput

    package = NEEDS.get(fmt)
    if package and importlib.util.find_spec(package) is None:
        raise BadInput(
            f"export --format {fmt} needs the {package} package: pip install 'safecli[export]'"
        )


def export_frame(engine) -> pd.DataFrame:
    """Metric rows joined with their run's labels and stored configuration."""
    from safecli.store.queries import metrics_frame, runs_frame

    df = metrics_frame(engine)
    if df.empty:
        return df.assign(config_json=pd.Series(dtype=str))
    runs = runs_frame(engine, with_config=True)[["run_id", "config_json", "status"]]
    df = df.drop(columns=["status"]).merge(runs, on="run_id", how="left")
    decided = (df["episodes"] - df["started_terminal"]).where(lambda d: d > 0)
    df["unsafe_pct"] = 100.0 * df["unsafe"] / decided
    df["goal_pct"] = 100.0 * df["goal"] / decided
    return df


def export(engine, fmt: str, out: Path) -> list[Path]:
    """Write the export in ``fmt`` under ``out``; return the files written."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r} (available: {', '.join(FORMATS)})")
    require(fmt)
    df = export_frame(engine)
    from safecli.report.output import Staged

    out = Path(out)
    stage = Staged(out)
    try:
        if fmt == "csv":
            df.to_csv(stage.tmp / "metrics.csv", index=False)
        elif fmt == "parquet":
            df.to_parquet(stage.tmp / "metrics.parquet", index=False)
        else:
            dirs = _tensorboard(df, stage.tmp)
        _, targets = stage.files()
        # A re-export replaces a run's event files (new names), never appends to them.
        stale = {old for t in targets for old in t.parent.glob("events.out.tfevents.*")}
        written = stage.commit()
        for old in stale - set(written):
            old.unlink(missing_ok=True)
    finally:
        stage.discard()
    return written if fmt != "tensorboard" else [out / d.relative_to(stage.tmp) for d in dirs]


def run_dir(row) -> str:
    cell = row.algo if pd.isna(row.theta) else f"{row.algo}-theta{row.theta:g}"
    return f"{row.env}/{cell}/seed{int(row.seed)}-run{int(row.run_id)}"


def _tensorboard(df: pd.DataFrame, out: Path) -> list[Path]:
    from torch.utils.tensorboard import SummaryWriter

    dirs = []
    for _, g in df.groupby("run_id", sort=True):
        first = g.iloc[0]
        path = out / run_dir(first)
        dirs.append(path)
        with SummaryWriter(log_dir=str(path)) as w:
            w.add_text("config", "```\n" + _pretty(first["config_json"]) + "\n```", 0)
            for r in g.sort_values(["phase", "step"]).itertuples():
                for name in ("unsafe_pct", "goal_pct", *SCALARS):
                    value = getattr(r, name)
                    if value is not None and not pd.isna(value):
                        w.add_scalar(f"{r.phase}/{name}", float(value), int(r.step))
    return dirs


def _pretty(config_json: str | None) -> str:
    try:
        return json.dumps(json.loads(config_json or "{}"), indent=2, sort_keys=True)
    except ValueError:
        return str(config_json)
