"""One metric vocabulary: summaries, the store's columns and the rows a job writes agree,
and a key outside it is an error rather than a silent drop."""

from __future__ import annotations

import numpy as np
import pytest

from safecli.agents.loop import summarise_episodes
from safecli.core.metrics import METRIC_FIELDS, UnknownMetric, metric_row
from safecli.store.schema import Metric


def test_store_columns_are_the_vocabulary():
    columns = set(Metric.__table__.columns.keys()) - {"id", "run_id", "phase", "step"}
    assert columns == set(METRIC_FIELDS)


def test_episode_summaries_use_only_the_vocabulary():
    summary = summarise_episodes(
        np.array([1, 2, 3, 1]), np.ones(4), np.arange(4), mask_fallbacks=1, mask_removed=2,
        mask_steps=4,
    )  # fmt: skip
    assert metric_row(summary) == summary


def test_a_misspelt_metric_is_an_error():
    with pytest.raises(UnknownMetric, match="retrun_mean"):
        metric_row({"episodes": 3, "retrun_mean": 1.0})
