"""`design_seeds`: a preset table records the seeds its settings were chosen on; runs carry
it, it enters no hash, and `report goals` never calls those seeds held out."""

from __future__ import annotations

import json
import sqlite3

import pytest

from safecli.config import ConfigError, expand_runs, load_experiments, seed_items
from tests.conftest import TINY_TOML

DESIGNED = (
    TINY_TOML
    + """
[presets.designed.domains.continuum.algos.two-dqn]
design_seeds = [0, "3-4"]
"""
)


def _exp(tmp_path, text=DESIGNED):
    path = tmp_path / "experiments.toml"
    path.write_text(text)
    return load_experiments(path), path


def test_seed_items_expand_ranges():
    assert seed_items([0, "3-5", 9]) == [0, 3, 4, 5, 9]
    with pytest.raises(ConfigError, match="backwards"):
        seed_items(["5-3"])


def test_design_seeds_enter_no_hash_and_reach_the_cell(tmp_path):
    exp, _ = _exp(tmp_path)
    (designed,) = expand_runs(exp, ["continuum"], ["two-dqn"], "designed", [0.9])
    (plain,) = expand_runs(exp, ["continuum"], ["two-dqn"], "tiny", [0.9])
    assert designed.design_seeds == (0, 3, 4) and plain.design_seeds == ()
    assert designed.config_hash == plain.config_hash


@pytest.mark.parametrize("value", ['"0-4"', "[-1]", '["a-b"]', "[]"])
def test_a_malformed_record_is_bad_input(tmp_path, value):
    text = TINY_TOML + f"\n[presets.designed.defaults]\ndesign_seeds = {value}\n"
    with pytest.raises(ConfigError, match="design_seeds"):
        _exp(tmp_path, text)


def test_base_tables_take_no_design_record(tmp_path):
    """Only a preset's tables record design seeds: the base layers are not a design."""
    with pytest.raises(ConfigError, match="design_seeds"):
        _exp(tmp_path, TINY_TOML.replace("[defaults]", "[defaults]\ndesign_seeds = [0]"))


def test_runs_record_them_and_goals_leave_them_out(cli, tmp_path):
    _, config = _exp(tmp_path)
    db = tmp_path / "g.db"
    for algo, preset in (("dqn", "designed"), ("two-dqn", "designed")):
        res = cli(
            "run", "--env", "continuum", "--algo", algo, "--preset", preset, "--theta", "0.9",
            "--seed", "0", "--seed", "1", "--seed", "2", "--seed", "3", "--seed", "5",
            "--config", str(config), "--db", f"sqlite:///{db}", "-q",
            "--set", "defaults.train_steps=200", "--set", "defaults.checkpoint_every=100",
            "--set", "defaults.learning_starts=50", "--set", "defaults.final_episodes=5",
            "--set", "defaults.eval_episodes=2", "--set", "algos.two-dqn.stage1_steps=100",
        )  # fmt: skip
        assert res.returncode == 0, res.stderr
    with sqlite3.connect(db) as con:
        recorded = dict(con.execute("select algo, design_seeds_json from runs").fetchall())
    assert json.loads(recorded["two-dqn"]) == [0, 3, 4] and json.loads(recorded["dqn"]) == []
    from safecli.report.goals import _subsets
    from safecli.store.engine import make_engine
    from safecli.store.queries import design_seeds_of

    engine = make_engine(f"sqlite:///{db}", create=False)
    try:
        design = design_seeds_of(engine)
        ids = [int(i) for i in design]
    finally:
        engine.dispose()

    class Cell:  # the one attribute `_subsets` reads of a Table-1 row
        run_ids = ids

    split = _subsets([0, 1, 2, 3, 5, 1000, 1001], {"two-dqn": Cell}, design)
    assert split == {"held-out": [1, 2, 5], "confirmation": [1000, 1001]}
    unknown = {i: None for i in ids}  # runs made before the record: no held-out split
    assert "held-out" not in _subsets([0, 1, 2], {"two-dqn": Cell}, unknown)
