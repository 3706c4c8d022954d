"""safecli export: csv/parquet rows equal the metrics table; TensorBoard reads its files."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from safecli.store import runs as store
from safecli.store.engine import make_engine


@pytest.fixture
def small_db(tmp_path):
    url = f"sqlite:///{tmp_path / 'x.db'}"
    engine = make_engine(url)
    for algo, theta in (("dqn", None), ("two-dqn", 0.9)):
        ids = store.register_runs(
            engine,
            config_hash=f"hash-{algo}",
            seeds=[0, 1],
            env="continuum",
            algo=algo,
            theta=theta,
            preset="tiny",
            config_json=json.dumps({"algo": algo, "train": {"lr": 1e-3}}),
            total_steps=200,
            provenance={},
        )
        rows = [
            dict(
                run_id=i,
                step=step,
                phase=phase,
                stage=1,
                episodes=10,
                goal=6,
                unsafe=2,
                timeout=1,
                started_terminal=1,
                return_mean=float(step) / 100 + s,
                return_std=0.1,
                steps_mean=5.0,
            )
            for s, i in ids.items()
            for step in (100, 200)
            for phase in ("train", "rollout")
        ]
        store.upsert_metrics(engine, rows)
    engine.dispose()
    return url


def test_csv_and_parquet_rows_with_labels(small_db, tmp_path, cli):
    for fmt in ("csv", "parquet"):
        out = tmp_path / fmt
        r = cli("export", "--format", fmt, "--out", str(out), "--db", small_db)
        assert r.returncode == 0, r.stderr
        df = (
            pd.read_csv(out / "metrics.csv")
            if fmt == "csv"
            else pd.read_parquet(out / "metrics.parquet")
        )
        assert len(df) == 16 and {"env", "algo", "theta", "seed", "config_json"} <= set(df)
        assert set(df["algo"]) == {"dqn", "two-dqn"}
        assert df["unsafe_pct"].iloc[0] == pytest.approx(100 * 2 / 9)


def test_tensorboard_one_directory_per_run(small_db, tmp_path, cli):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "tb"
    for _ in range(2):  # a re-export replaces the event files instead of doubling them
        r = cli("export", "--format", "tensorboard", "--out", str(out), "--db", small_db)
        assert r.returncode == 0, r.stderr
    dirs = sorted(p.parent for p in out.rglob("events.out.tfevents.*"))
    assert len(dirs) == 4 and (out / "continuum" / "two-dqn-theta0.9").is_dir()
    acc = EventAccumulator(str(out / "continuum" / "dqn" / "seed1-run2")).Reload()
    points = acc.Scalars("train/return_mean")
    assert [(p.step, round(p.value, 6)) for p in points] == [(100, 2.0), (200, 3.0)]


def test_bad_format_is_one_line_and_writes_nothing(small_db, tmp_path, cli):
    r = cli("export", "--format", "xlsx", "--out", str(tmp_path / "no"), "--db", small_db)
    assert r.returncode == 2 and not (tmp_path / "no").exists()


def test_filters_keep_only_the_rows_asked_for(small_db, tmp_path, cli):
    out = tmp_path / "f"
    only = ("--algo", "two-dqn", "--env", "continuum")
    r = cli("export", "--out", str(out), "--db", small_db, *only)
    assert r.returncode == 0, r.stderr
    assert set(pd.read_csv(out / "metrics.csv")["algo"]) == {"two-dqn"}


def test_a_group_filter_means_its_algorithms(small_db, tmp_path, cli):
    out = tmp_path / "g"
    r = cli("export", "--out", str(out), "--db", small_db, "--algo", "all", "--preset", "none")
    assert r.returncode == 0, r.stderr
    assert pd.read_csv(out / "metrics.csv").empty  # no run of preset "none"


def test_json_lists_the_files_written(small_db, tmp_path, cli):
    r = cli("export", "--out", str(tmp_path / "j"), "--db", small_db, "--json")
    assert r.returncode == 0, r.stderr
    payload = json.loads(r.stdout)
    assert payload["format"] == "csv" and payload["files"] == [str(tmp_path / "j" / "metrics.csv")]


def test_unknown_filter_value_is_one_line_exit_2(small_db, tmp_path, cli):
    r = cli("export", "--out", str(tmp_path / "no"), "--db", small_db, "--algo", "sac")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "no").exists()
