"""The metric vocabulary: the columns a metric point has, named once.

`agents.loop.summarise_episodes` produces these keys, `store.schema.Metric` stores them
and `store.runs.upsert_metrics` writes them. `metric_row` turns a summary into a row and
refuses a key it does not know, so a misspelt metric fails loudly instead of vanishing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# What a metric point holds besides its key (run_id, phase, step).
METRIC_FIELDS = (
    "stage",
    "episodes",
    "goal",
    "unsafe",
    "timeout",
    "started_terminal",
    "return_mean",
    "return_std",
    "steps_mean",
    "goal_steps_mean",
    "mask_fallback_rate",
    "mask_removed_mean",
    "wall_seconds",
    "extra_json",  # per-algorithm extras as JSON (tabular-safety: its error against VI)
)


class UnknownMetric(KeyError):
    """A summary carried a key that is not a metric column."""


def metric_row(summary: dict[str, Any]) -> dict[str, Any]:
    """The metric columns of ``summary``; an unknown key is an error, not a silent drop."""
    unknown = sorted(set(summary) - set(METRIC_FIELDS))
    if unknown:
        raise UnknownMetric(f"not metric columns: {unknown} (known: {', '.join(METRIC_FIELDS)})")
    return dict(summary)


def unsafe_pct(unsafe, episodes, started_terminal):
    """The unsafe-episode rate in %, the one definition every report uses: 100 × unsafe
    episodes / episodes that did not start in a terminal region (such a start ends at once
    and decides nothing). NaN where no episode decided anything.

    Takes scalars or equal-length arrays/Series (counts summed however the caller pools
    them); returns a float for scalars, an ndarray otherwise.
    """
    u = np.asarray(unsafe, dtype=float)
    decided = np.asarray(episodes, dtype=float) - np.asarray(started_terminal, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        pct = np.where(decided > 0, 100.0 * u / decided, np.nan)
    return float(pct) if pct.ndim == 0 else pct
