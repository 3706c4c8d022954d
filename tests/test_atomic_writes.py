"""Every file safecli writes is written in full or not at all: a full disk mid-write
leaves the previous file (or none) and one line naming the file and the disk."""

from __future__ import annotations

import errno
import io
from pathlib import Path

import pytest
import torch

from safecli.runner import checkpoints, policies


class _FillsUp(io.FileIO):
    """A file on a disk with ``room`` bytes left: then every write fails with ENOSPC."""

    room = 600

    def write(self, data) -> int:
        if self.tell() + len(data) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().write(data)


@pytest.fixture
def full_disk(monkeypatch):
    monkeypatch.setattr(checkpoints, "open", lambda p, mode: _FillsUp(p, "w"), raising=False)


def test_a_full_disk_while_saving_a_checkpoint_names_the_file_and_the_disk(tmp_path, full_disk):
    path = tmp_path / "ck" / "h-seeds-0.pt"
    with pytest.raises(checkpoints.CheckpointWriteError) as caught:
        checkpoints.save_atomic(path, {"trainer": {"w": torch.zeros(10_000)}})
    message = str(caught.value)
    assert "ENOSPC" in message and str(path) in message and "disk holding" in message
    assert "unexpected pos" not in message
    assert list(path.parent.iterdir()) == []  # no temporary file, no half checkpoint


def test_a_full_disk_while_keeping_a_policy_keeps_the_old_file(tmp_path, full_disk):
    path = tmp_path / "run-1.pt"
    path.write_bytes(b"the previous file")
    state = {"format": policies.FORMAT, "spec_json": '{"run_id": 1, "algo": "dqn", '
             '"config_hash": "h"}', "q": {"flat": torch.zeros(10_000)}}  # fmt: skip
    with pytest.raises(OSError, match="ENOSPC"):
        policies.save(path, state)
    assert [p.name for p in tmp_path.iterdir()] == ["run-1.pt"]
    assert path.read_bytes() == b"the previous file"


def test_export_and_schema_leave_the_previous_file_when_writing_fails(tmp_path, monkeypatch):
    from safecli.report import output

    out = tmp_path / "schema.json"
    out.write_text("old")

    def fails(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", fails)
    with pytest.raises(OSError):
        output.write_text_atomic(out, "new")
    monkeypatch.undo()
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["schema.json"]


def test_an_export_cut_short_leaves_the_previous_export(tmp_path, monkeypatch):
    import pandas as pd

    from safecli.report.export import export
    from safecli.store.engine import make_engine

    engine = make_engine(f"sqlite:///{tmp_path / 'e.db'}")
    out = tmp_path / "export"
    export(engine, "csv", out)
    before = (out / "metrics.csv").read_bytes()

    def cut_short(self, path, **kwargs):
        Path(path).write_text("env,algo\nhalf a ro")
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(pd.DataFrame, "to_csv", cut_short)
    with pytest.raises(OSError):
        export(engine, "csv", out)
    engine.dispose()
    assert (out / "metrics.csv").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.db", "export"]
