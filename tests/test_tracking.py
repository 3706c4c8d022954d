"""`run --log tensorboard`: live event files with export's tags; export's wall times and
HParams; a tracker that fails never stops training."""

from __future__ import annotations

import pytest

from safecli import tracking
from safecli.tracking import RunLabels, Trackers
from tests.conftest import run_cli

pytest.importorskip("tensorboard")


def _scalars(path) -> dict[str, list[tuple[int, float, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(path)).Reload()
    return {
        tag: [(p.step, round(p.value, 9), p.wall_time) for p in acc.Scalars(tag)]
        for tag in acc.Tags()["scalars"]
    }


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One tiny DQN run on Continuum World (one seed) logged live to TensorBoard."""
    from tests.conftest import TINY_TOML

    folder = tmp_path_factory.mktemp("live")
    config = folder / "experiments.toml"
    config.write_text(TINY_TOML)
    db = f"sqlite:///{folder / 'r.db'}"
    res = run_cli(
        "run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--seeds", "1",
        "--config", str(config), "--db", db, "--log", "tensorboard", "-q",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return folder, db


def test_live_log_writes_one_event_directory_per_run(trained):
    folder, _ = trained
    runs = sorted(p.parent for p in (folder / "r.results" / "tensorboard").rglob("events.*"))
    assert [p.relative_to(folder / "r.results" / "tensorboard").as_posix() for p in runs] == [
        "continuum/dqn/seed0-run1"
    ]
    tags = _scalars(runs[0])
    assert [s for s, _, _ in tags["train/return_mean"]] == [200, 400, 600]
    assert "final/unsafe_pct" in tags and "rollout/goal_pct" in tags


def test_export_writes_the_same_tags_values_and_training_wall_times(trained, tmp_path):
    folder, db = trained
    res = run_cli("export", "--format", "tensorboard", "--out", str(tmp_path), "--db", db)
    assert res.returncode == 0, res.stderr
    live = _scalars(folder / "r.results" / "tensorboard" / "continuum/dqn/seed0-run1")
    exported = _scalars(tmp_path / "continuum/dqn/seed0-run1")
    assert set(live) == set(exported)
    for tag in live:
        assert [p[:2] for p in live[tag]] == [p[:2] for p in exported[tag]], tag
        # The event times are training's (within the run's first-claim slack), not now's.
        for (_, _, t_live), (_, _, t_export) in zip(live[tag], exported[tag], strict=True):
            assert abs(t_live - t_export) < 30, tag


def test_export_writes_hparams_in_the_runs_own_event_file(trained, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    _, db = trained
    res = run_cli("export", "--format", "tensorboard", "--out", str(tmp_path), "--db", db)
    assert res.returncode == 0, res.stderr
    path = tmp_path / "continuum/dqn/seed0-run1"
    assert len(list(path.glob("events.*"))) == 1 and not [p for p in path.iterdir() if p.is_dir()]
    acc = EventAccumulator(str(path)).Reload()
    content = acc.PluginTagToContent("hparams")
    info = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    params = info.session_start_info.hparams
    assert params["algo"].string_value == "dqn" and params["env"].string_value == "continuum"
    assert params["train.train_steps"].number_value == 600


class Broken:
    def __init__(self, root):
        pass

    def start(self, run, config):
        raise RuntimeError("tracker is down")

    def log(self, run, rows):  # pragma: no cover - dropped at start
        raise AssertionError

    def close(self):  # pragma: no cover
        raise AssertionError


def test_a_failing_tracker_is_dropped_with_one_warning(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(tracking.LOGGERS, "broken", Broken)
    trackers = Trackers(["broken"], tmp_path, [RunLabels(1, "continuum", "dqn", None, 0)])
    trackers.start({1: {}})
    trackers.log([{"run_id": 1, "phase": "train", "step": 1, "episodes": 1}])
    trackers.close()
    assert capsys.readouterr().err.count("--log broken stopped: tracker is down") == 1


def test_unknown_tracker_exits_2(tmp_path):
    res = run_cli(
        "run", "--env", "continuum", "--algo", "dqn", "--log", "mlflow",
        "--db", f"sqlite:///{tmp_path / 'x.db'}",
    )  # fmt: skip
    assert res.returncode == 2 and "--log: unknown value 'mlflow'" in res.stderr
    assert list(tmp_path.iterdir()) == []
