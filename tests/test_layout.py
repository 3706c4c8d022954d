"""The names a run leaves behind, defined once (safecli/core/layout.py), and the one error
type a store call raises."""

from __future__ import annotations

import pytest
from sqlalchemy.exc import IntegrityError

from safecli.core.layout import (
    BEST,
    DEPLOY,
    LAST,
    PAPER,
    FinalEvaluation,
    checkpoint_path,
    checkpoints_of,
)
from safecli.store.engine import StoreError, make_engine
from safecli.store.retry import retrying


def test_each_final_evaluation_keeps_the_phase_name_databases_hold():
    """(network, rule) → the phase string already stored in committed databases."""
    assert FinalEvaluation().phase == "final"
    assert FinalEvaluation(BEST, PAPER).phase == "final_best"
    assert FinalEvaluation(LAST, DEPLOY).phase == "final_rule"
    assert FinalEvaluation(BEST, DEPLOY).phase == "final_best_rule"
    with pytest.raises(ValueError, match="no final evaluation"):
        FinalEvaluation("middle", PAPER)


def test_a_checkpoint_file_name_is_read_back_as_its_seeds(tmp_path):
    path = checkpoint_path(tmp_path, "abc", [0, 3, 12])
    path.parent.mkdir(parents=True)
    path.write_bytes(b"")
    checkpoint_path(tmp_path, "other", [1]).write_bytes(b"")
    assert checkpoints_of(tmp_path, "abc") == {path: {0, 3, 12}}


def test_a_database_error_no_wait_heals_is_a_store_error(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'x.db'}")

    @retrying
    def clash(engine):
        raise IntegrityError("INSERT …", {}, Exception("UNIQUE constraint failed: runs.id"))

    with pytest.raises(StoreError, match="IntegrityError: UNIQUE constraint failed"):
        clash(engine)
    engine.dispose()
