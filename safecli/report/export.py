"""``safecli export``: every metric row with its run's labels, for tools outside safecli.

- ``csv`` / ``parquet``: one file, ``metrics.csv`` / ``metrics.parquet``, one row per
  (run, step, phase) with the metric fields and the run's env, algo, θ, seed, preset,
  status, config hash and its stored settings (``config_json``);
- ``tensorboard``: one event-file directory per run, ``<env>/<algo>[-theta<θ>]/seed<S>-run<ID>``
  (so TensorBoard's run selector groups seeds of one cell), scalars ``<phase>/<metric>``
  at the env step, with the unsafe and goal shares as percentages of decided episodes —
  the tags ``safecli run --log tensorboard`` writes live (`safecli.tracking`). Each event
  carries its training wall time (the run's start plus the row's seconds of training),
  and each run its HParams (labels and scalar settings) with its final metrics.

Every export is written as reports are (`safecli.report.output.Staged`): in full in a
temporary folder beside ``out``, then renamed into place, so a full disk or a kill leaves
the previous export (or none), never a truncated ``metrics.csv``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pandas as pd

from safecli.tracking import RunLabels, hparams, scalar_tags

FORMATS = ("csv", "parquet", "tensorboard")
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


def export(engine, fmt: str, out: Path, **only: list[str] | None) -> list[Path]:
    """Write the export in ``fmt`` under ``out``; return the files written. ``only``:
    keep the rows whose ``env``, ``algo`` or ``preset`` is among the values given."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r} (available: {', '.join(FORMATS)})")
    require(fmt)
    df = export_frame(engine)
    for column, values in only.items():
        if values and not df.empty:
            df = df[df[column].isin(values)]
    from safecli.report.output import Staged

    out = Path(out)
    stage = Staged(out)
    try:
        if fmt == "csv":
            df.to_csv(stage.tmp / "metrics.csv", index=False)
        elif fmt == "parquet":
            df.to_parquet(stage.tmp / "metrics.parquet", index=False)
        else:
            dirs = _tensorboard(df, stage.tmp, _run_starts(engine))
        _, targets = stage.files()
        # A re-export replaces a run's event files (new names), never appends to them.
        stale = {old for t in targets for old in t.parent.glob("events.out.tfevents.*")}
        written = stage.commit()
        for old in stale - set(written):
            old.unlink(missing_ok=True)
    finally:
        stage.discard()
    return written if fmt != "tensorboard" else [out / d.relative_to(stage.tmp) for d in dirs]


def _run_starts(engine) -> dict[int, float]:
    """Each run's training start, seconds since the epoch (UTC, as the store keeps it)."""
    from safecli.store.queries import runs_frame

    runs = runs_frame(engine)
    if runs.empty:
        return {}
    starts = pd.to_datetime(runs["started_at"]).dt.tz_localize("UTC")
    return {
        int(i): t.timestamp() for i, t in zip(runs["run_id"], starts, strict=True) if pd.notna(t)
    }


def _tensorboard(df: pd.DataFrame, out: Path, starts: dict[int, float]) -> list[Path]:
    from torch.utils.tensorboard import SummaryWriter

    dirs = []
    for run_id, g in df.groupby("run_id", sort=True):
        first = g.iloc[0]
        run = _labels(first)
        path = out / run.path
        dirs.append(path)
        start = starts.get(int(run_id))
        with SummaryWriter(log_dir=str(path)) as w:
            w.add_text("config", "```\n" + _pretty(first["config_json"]) + "\n```", 0, start)
            finals: dict[str, float] = {}
            for r in g.sort_values(["phase", "step"]).itertuples():
                # Training wall time; a run never started (no start recorded) gets now's.
                when = None if start is None else start + float(r.wall_seconds or 0.0)
                for tag, value in scalar_tags(r):
                    w.add_scalar(tag, value, int(r.step), walltime=when)
                    if r.phase == "final":
                        finals[tag] = value
            _write_hparams(w, hparams(run, _config(first["config_json"])), finals)
    return dirs


def _labels(row) -> RunLabels:
    theta = None if pd.isna(row.theta) else float(row.theta)
    return RunLabels(int(row.run_id), row.env, row.algo, theta, int(row.seed))


def run_dir(row) -> str:
    return _labels(row).path


def _write_hparams(writer, params: dict, metrics: dict[str, float]) -> None:
    """HParams in the run's own event file (``add_hparams`` would open a sub-run)."""
    from torch.utils.tensorboard.summary import hparams as hparams_summary

    if not metrics:  # the HParams dashboard needs a metric; the final ones are the results
        metrics = {"final/return_mean": float("nan")}
    for summary in hparams_summary(params, metrics):
        writer.file_writer.add_summary(summary)


def _config(config_json: str | None) -> dict:
    try:
        return json.loads(config_json or "{}")
    except ValueError:
        return {}


def _pretty(config_json: str | None) -> str:
    try:
        return json.dumps(json.loads(config_json or "{}"), indent=2, sort_keys=True)
    except ValueError:
        return str(config_json)
