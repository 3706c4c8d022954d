"""Live experiment tracking: metric rows streamed to a tracker while a run trains.

``safecli run --log tensorboard`` gives each training job a `TensorBoardLogger`, which
writes one event directory per run (``<results>/tensorboard/<env>/<algo>[-theta<θ>]/
seed<S>-run<ID>``) with the tags ``safecli export --format tensorboard`` writes
(`scalar_tags`), as each checkpoint's rows reach the database. Point TensorBoard at the
folder during training: ``tensorboard --logdir results/safecli.results/tensorboard``.

A tracker is anything with the `RunLogger` methods; `LOGGERS` maps a ``--log`` name to a
factory ``(log_root: Path) -> RunLogger``. An MLflow or Weights & Biases logger is one
class plus one entry there (as an optional extra: only its factory imports the library).
A logger's failure never stops training: it is reported once and the logger is dropped.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

# Scalars per metric row, besides the derived percentages (export writes the same ones).
SCALARS = ("return_mean", "return_std", "steps_mean", "mask_fallback_rate", "episodes")


@dataclass(frozen=True)
class RunLabels:
    """What names a run in a tracker: its cell and seed."""

    run_id: int
    env: str
    algo: str
    theta: float | None
    seed: int

    @property
    def path(self) -> str:
        """``<env>/<algo>[-theta<θ>]/seed<S>-run<ID>``: TensorBoard groups a cell's seeds."""
        cell = self.algo if self.theta is None else f"{self.algo}-theta{self.theta:g}"
        return f"{self.env}/{cell}/seed{self.seed}-run{self.run_id}"


class RunLogger(Protocol):
    """A tracker of training runs. ``rows`` are metric rows as stored (`safecli.core.metrics`),
    each with ``run_id``, ``phase`` and ``step``; ``log`` is called as they are written."""

    def start(self, run: RunLabels, config: dict[str, Any]) -> None: ...

    def log(self, run: RunLabels, rows: list[dict[str, Any]]) -> None: ...

    def close(self) -> None: ...


def _number(value: Any) -> float | None:
    if value is None:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(x) else x


def scalar_tags(row: Any) -> Iterator[tuple[str, float]]:
    """The ``(tag, value)`` scalars of one metric row (a dict or a pandas row): tags
    ``<phase>/<metric>``, unsafe and goal shares in % of the episodes not started terminal."""
    get = row.get if isinstance(row, dict) else lambda k, d=None: getattr(row, k, d)
    decided = (_number(get("episodes")) or 0) - (_number(get("started_terminal")) or 0)
    derived = {}
    if decided > 0:
        derived = {
            "unsafe_pct": 100.0 * (_number(get("unsafe")) or 0) / decided,
            "goal_pct": 100.0 * (_number(get("goal")) or 0) / decided,
        }
    phase = get("phase")
    for name in ("unsafe_pct", "goal_pct", *SCALARS):
        value = derived.get(name) if name in derived else _number(get(name))
        if value is not None:
            yield f"{phase}/{name}", value


def hparams(run: RunLabels, config: dict[str, Any]) -> dict[str, Any]:
    """The run's labels and its scalar settings (dotted keys), as TensorBoard's HParams."""
    out: dict[str, Any] = {"env": run.env, "algo": run.algo, "seed": run.seed}
    out["theta"] = "none" if run.theta is None else float(run.theta)

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        elif isinstance(value, bool | int | float | str):
            out.setdefault(prefix, value)
        elif value is not None:
            out.setdefault(prefix, str(value))

    walk("", {k: v for k, v in config.items() if k in ("train", "algo_settings")})
    return out


class TensorBoardLogger:
    """One torch ``SummaryWriter`` per run under ``log_root``."""

    def __init__(self, log_root: Path):
        from torch.utils.tensorboard import SummaryWriter

        self._writer_cls = SummaryWriter
        self.log_root = Path(log_root)
        self._writers: dict[int, Any] = {}

    def _writer(self, run: RunLabels):
        if run.run_id not in self._writers:
            path = self.log_root / run.path
            self._writers[run.run_id] = self._writer_cls(log_dir=str(path))
        return self._writers[run.run_id]

    def start(self, run: RunLabels, config: dict[str, Any]) -> None:
        import json

        text = json.dumps(config, indent=2, sort_keys=True, default=str)
        self._writer(run).add_text("config", "```\n" + text + "\n```", 0)

    def log(self, run: RunLabels, rows: list[dict[str, Any]]) -> None:
        w = self._writer(run)
        for row in rows:
            for tag, value in scalar_tags(row):
                w.add_scalar(tag, value, int(row["step"]))
        w.flush()  # visible in TensorBoard now, not when the run ends

    def close(self) -> None:
        for w in self._writers.values():
            w.close()
        self._writers.clear()


# --log NAME → factory(log_root). Each factory imports its library only when chosen.
LOGGERS: dict[str, Callable[[Path], RunLogger]] = {"tensorboard": TensorBoardLogger}
# What each logger needs installed (checked before any run starts).
NEEDS = {"tensorboard": "tensorboard"}


def log_root(results_dir: str | Path, name: str) -> Path:
    """Where logger ``name`` writes for a results folder: ``<results>/<name>``."""
    return Path(results_dir) / name


class Trackers:
    """The chosen loggers of one training job, fed per run; a failing one is dropped."""

    def __init__(self, names: Iterable[str], results_dir: str | Path, runs: list[RunLabels]):
        self._runs = {r.run_id: r for r in runs}
        self._loggers: dict[str, RunLogger] = {}
        for name in names:
            try:
                self._loggers[name] = LOGGERS[name](log_root(results_dir, name))
            except Exception as exc:  # tracking is a side channel: training goes on
                self._drop(name, exc)

    def _drop(self, name: str, exc: Exception) -> None:
        print(f"safecli: warning: --log {name} stopped: {exc}", file=sys.stderr)
        self._loggers.pop(name, None)

    def _each(self, call: Callable[[RunLogger], Any]) -> None:
        for name, logger in list(self._loggers.items()):
            try:
                call(logger)
            except Exception as exc:
                self._drop(name, exc)

    def start(self, configs: dict[int, dict[str, Any]]) -> None:
        runs = list(self._runs.values())
        self._each(lambda lg: [lg.start(r, configs.get(r.run_id, {})) for r in runs])

    def log(self, rows: list[dict[str, Any]]) -> None:
        by_run: dict[int, list[dict[str, Any]]] = {}
        for row in rows:
            by_run.setdefault(int(row["run_id"]), []).append(row)
        self._each(lambda lg: [lg.log(self._runs[i], rr) for i, rr in by_run.items()])

    def close(self) -> None:
        self._each(lambda lg: lg.close())
