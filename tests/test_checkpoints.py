"""Checkpoint files: atomic round trip, and an older layout is ignored (not a crash)."""

import logging

import torch

from safecli.runner import checkpoints


def test_round_trip(tmp_path):
    path = tmp_path / "ck.pt"
    checkpoints.save_atomic(path, {"trainer": {"x": torch.arange(3)}})
    state = checkpoints.load(path)
    assert torch.equal(state["trainer"]["x"], torch.arange(3))
    assert checkpoints.load(tmp_path / "absent.pt") is None


def test_older_format_is_treated_as_absent(tmp_path, caplog):
    path = tmp_path / "old.pt"
    torch.save({"trainer": {"replay": {"obs": torch.zeros(1)}}}, path)  # no "format" key
    with caplog.at_level(logging.WARNING):
        assert checkpoints.load(path) is None
    assert "older checkpoint format" in caplog.text
