"""Training settings in an algorithm's tables: that algorithm's own, layered like its knobs
(each table wins over the domain layer of its level, a preset over the file), checked like
the domain's, and changing that algorithm's cells only."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from typer.testing import CliRunner

from safecli.cli import app
from safecli.config import (
    AlgoSettings,
    ConfigError,
    TrainSettings,
    expand_runs,
    load_experiments,
    schema_spec,
)
from safecli.config.schema import json_schema, problems
from safecli.config.sweep import sweep_specs
from safecli.runner.stage1 import stage1_key
from tests.conftest import TINY_TOML
from tests.fixtures.config_hashes import current_hashes

REPO = Path(__file__).resolve().parents[1]

# Every table that can set a training key for DQN on Continuum World in preset "a", least
# specific first; the ``domain`` ones hold for every algorithm of the domain.
LAYERS = [
    ("defaults", True),
    ("domains.continuum", True),
    ("algos.dqn", False),
    ("domains.continuum.algos.dqn", False),
    ("presets.a.defaults", True),
    ("presets.a.domains.continuum", True),
    ("presets.a.algos.dqn", False),
    ("presets.a.domains.continuum.algos.dqn", False),
]


def _exp(tmp_path: Path, text: str, sets: list[str] | None = None):
    path = tmp_path / "e.toml"
    path.write_text(text)
    return load_experiments(path, sets)


def _layered(upto: int) -> str:
    """LAYERS[0..upto], table i setting lr = (i + 1) / 1000."""
    return "".join(f"[{t}]\nlr = {(i + 1) / 1000}\n" for i, (t, _) in enumerate(LAYERS[: upto + 1]))


@pytest.mark.parametrize("upto", range(len(LAYERS)), ids=[t for t, _ in LAYERS])
def test_the_most_specific_table_wins_and_others_keep_the_domain_layer(tmp_path, upto):
    exp = _exp(tmp_path, _layered(upto) + "[presets.a]\n")
    domain = max(i for i, (_, shared) in enumerate(LAYERS[: upto + 1]) if shared)
    assert exp.train_settings("continuum", "a", "dqn").lr == (upto + 1) / 1000
    assert exp.train_settings("continuum", "a", "two-dqn").lr == (domain + 1) / 1000
    assert exp.train_settings("continuum", "a").lr == (domain + 1) / 1000
    (dqn,) = expand_runs(exp, ["continuum"], ["dqn"], "a")
    assert dqn.train.lr == (upto + 1) / 1000


def test_a_training_key_elsewhere_stays_there(tmp_path):
    text = "[presets.a]\n[presets.a.domains.urban.algos.dqn]\nreward_scale = 0.5\n"
    text += "[presets.b]\n"
    exp = _exp(tmp_path, text)
    assert exp.train_settings("urban", "a", "dqn").reward_scale == 0.5
    assert exp.train_settings("continuum", "a", "dqn").reward_scale == 1.0  # other domain
    assert exp.train_settings("urban", "b", "dqn").reward_scale == 1.0  # other preset


def test_training_keys_are_not_knobs_and_knobs_not_training_keys(tmp_path):
    text = "[presets.a]\n[presets.a.algos.two-dqn]\nlr = 5e-4\nsafety_loss = 'cross-entropy'\n"
    exp = _exp(tmp_path, text)
    assert exp.algo_settings("continuum", "two-dqn", "a").safety_loss == "cross-entropy"
    assert exp.train_settings("continuum", "a", "two-dqn").lr == 5e-4
    train = {f.name for f in dataclasses.fields(TrainSettings)}
    knobs = {f.name for f in dataclasses.fields(AlgoSettings)}
    assert not train & knobs  # one name, one meaning, in any table


def test_simulator_options_are_the_domains_alone(tmp_path):
    """Every algorithm of a domain meets the same simulator, so its seeds pair."""
    text = "[domains.subhunt.options]\nsize = 8\n[presets.a]\n"
    with pytest.raises(ConfigError, match=r"\[domains.subhunt.algos.dqn\].*set them in") as e:
        _exp(tmp_path, text + "[presets.a.domains.subhunt.algos.dqn.options]\nkill_radius = 2\n")
    assert "\n" not in str(e.value)
    exp = _exp(tmp_path, text)
    assert exp.train_settings("subhunt", "a", "dqn").options == {"size": 8}


def test_only_the_algorithms_cells_change_hash_with_set_on_the_shipped_file():
    """``--set`` on the shipped file: DQN's strong Navigation recipe moves its own cell
    alone, and a value equal to the domain's moves nothing."""
    before = current_hashes()
    key = "presets.strong.domains.navigation.algos.dqn.reward_scale"
    exp = load_experiments(REPO / "experiments.toml", [f"{key}=0.1"])
    assert exp.train_settings("navigation", "strong", "dqn").reward_scale == 0.1
    assert exp.train_settings("navigation", "strong", "two-dqn").reward_scale == 0.01
    after = current_hashes(exp)
    changed = sorted(k for k in before if before[k] != after[k])
    assert changed == ["strong/navigation/dqn/None"]
    same = load_experiments(REPO / "experiments.toml", [f"{key}=0.01"])
    assert current_hashes(same) == before


def test_deploy_shield_reads_two_dqns_training_keys_and_keeps_sharing_stage1(tmp_path):
    own = "[presets.a.domains.continuum.algos.two-dqn]\nlr = 5e-4\nn_step = 3\n"

    def keys(extra: str = ""):
        exp = _exp(tmp_path, TINY_TOML.replace("[presets.tiny]", "[presets.a]") + own + extra)
        two, shield = expand_runs(exp, ["continuum"], ["two-dqn", "deploy-shield"], "a", [0.9])
        return two, shield, stage1_key(two, [0]), stage1_key(shield, [0])

    two, shield, k_two, k_shield = keys()
    assert two.train.lr == shield.train.lr == 5e-4 and shield.train.n_step == 3
    assert k_two == k_shield
    # A stage-2 setting of the shield's own leaves stage 1 shared ...
    _, shield, k_two, k_shield = keys("[presets.a.algos.deploy-shield]\ndouble_q = true\n")
    assert shield.train.double_q and k_two == k_shield
    # ... one stage 1 reads does not: its stage 1 is then its own.
    _, shield, k_two, k_shield = keys("[presets.a.algos.deploy-shield]\nlr = 1e-3\n")
    assert shield.train.lr == 1e-3 and k_two != k_shield
    # DQN's recipe is no part of Two-DQN's stage 1.
    plain = _exp(tmp_path, TINY_TOML.replace("[presets.tiny]", "[presets.a]"))
    dqn_own = "[presets.a.algos.dqn]\nlr = 1e-4\nreward_scale = 0.1\n"
    with_dqn = _exp(tmp_path, TINY_TOML.replace("[presets.tiny]", "[presets.a]") + dqn_own)
    (a,) = expand_runs(plain, ["continuum"], ["two-dqn"], "a", [0.9])
    (b,) = expand_runs(with_dqn, ["continuum"], ["two-dqn"], "a", [0.9])
    assert a.config_hash == b.config_hash and stage1_key(a, [0]) == stage1_key(b, [0])


def test_every_theta_of_two_dqn_shares_one_stage1_with_its_own_training_keys(tmp_path):
    text = TINY_TOML + "[presets.tiny.algos.two-dqn]\nlr = 5e-4\n"
    specs = expand_runs(_exp(tmp_path, text), ["continuum"], ["two-dqn"], "tiny", [0.9, 0.95])
    assert len({s.config_hash for s in specs}) == 2
    assert len({stage1_key(s, [0, 1]) for s in specs}) == 1


def test_an_algorithms_own_thetas_and_the_theta_sweep(tmp_path):
    text = TINY_TOML + "[presets.tiny.algos.vi-dqn]\nthetas = [0.5, 0.8]\n"
    exp = _exp(tmp_path, text)
    cells = expand_runs(exp, ["continuum"], ["two-dqn", "vi-dqn"], "tiny")
    assert [(s.algo, s.theta) for s in cells] == [
        ("two-dqn", 0.9),
        ("vi-dqn", 0.5),
        ("vi-dqn", 0.8),
    ]
    pairs = [(a, ["continuum"]) for a in ("dqn", "two-dqn", "vi-dqn")]
    swept = sweep_specs(exp, pairs, "tiny", "theta", [0.95, 0.99])
    assert [(s.algo, s.theta) for s in swept] == [
        ("dqn", None),
        *((a, t) for a in ("two-dqn", "vi-dqn") for t in (0.95, 0.99)),
    ]


def test_a_one_knob_sweep_starts_from_each_algorithms_own_settings(tmp_path):
    text = TINY_TOML + "[presets.tiny.algos.dqn]\nreward_scale = 0.1\n"
    pairs = [(a, ["continuum"]) for a in ("dqn", "two-dqn")]
    swept = sweep_specs(_exp(tmp_path, text), pairs, "tiny", "lr", [1e-4, 1e-3])
    scales = {(s.algo, s.train.lr): s.train.reward_scale for s in swept}
    assert scales == {
        ("dqn", 1e-4): 0.1,
        ("dqn", 1e-3): 0.1,
        ("two-dqn", 1e-4): 1.0,
        ("two-dqn", 1e-3): 1.0,
    }


def test_design_seeds_beside_training_keys_reach_the_cell_and_no_hash(tmp_path):
    plain = TINY_TOML + "[presets.tiny.domains.continuum.algos.dqn]\nlr = 5e-4\n"
    designed = plain + 'design_seeds = ["0-2"]\n'
    (a,) = expand_runs(_exp(tmp_path, plain), ["continuum"], ["dqn"], "tiny")
    (b,) = expand_runs(_exp(tmp_path, designed), ["continuum"], ["dqn"], "tiny")
    assert b.design_seeds == (0, 1, 2) and a.design_seeds == ()
    assert a.config_hash == b.config_hash and b.train.lr == 5e-4


@pytest.mark.parametrize(
    ("table", "body", "said"),
    [
        ("presets.tiny.algos.dqn", "lr = 0", r"\[presets.tiny.algos.dqn\] lr must be in \(0, 1\]"),
        ("algos.dqn", "n_step = 0", r"\[algos.dqn\] n_step must be in \[1, 1000\], got 0"),
        (
            "presets.tiny.domains.continuum.algos.two-dqn",
            'q_loss = "l1"',
            r"\[presets.tiny.domains.continuum.algos.two-dqn\] q_loss must be one of huber, mse",
        ),
        ("domains.continuum.algos.dqn", "double_q = 1", "double_q has the wrong type"),
        (
            "presets.tiny.algos.dqn",
            "learning_starts = 600",
            r"\[domains.continuum.algos.dqn\] \(preset tiny\).learning_starts \(600\) must be < "
            r"train_steps \(600\)",
        ),
        (
            "presets.tiny.domains.urban.algos.penalty-dqn",
            "batch_size = 4000",
            r"\[domains.urban.algos.penalty-dqn\] \(preset tiny\).batch_size \(4000\) must be <= "
            r"buffer_size \(2000\)",
        ),
        ("presets.tiny.algos.dqn", "lrr = 0.1", r"\[presets.tiny.algos.dqn\]: unknown key 'lrr'"),
    ],
)
def test_a_bad_training_key_in_an_algorithms_table_is_one_line_naming_it(
    tmp_path, table, body, said
):
    with pytest.raises(ConfigError, match=said) as e:
        _exp(tmp_path, f"{TINY_TOML}[{table}]\n{body}\n")
    assert str(e.value).startswith(str(tmp_path / "e.toml")) and "\n" not in str(e.value)


def test_a_cross_field_check_holds_on_the_merged_cell(tmp_path):
    """A per-algorithm key may repair what only the merged layers show: DQN's own
    train_steps above the preset's learning_starts is fine, even where another
    algorithm's cell would not be."""
    text = TINY_TOML + "[presets.tiny.algos.dqn]\ntrain_steps = 2000\nlearning_starts = 1500\n"
    exp = _exp(tmp_path, text)
    assert exp.train_settings("continuum", "tiny", "dqn").learning_starts == 1500
    assert exp.train_settings("continuum", "tiny", "two-dqn").learning_starts == 100


def test_set_a_bad_per_algorithm_training_key_exits_2_with_one_line(tmp_path):
    config = tmp_path / "e.toml"
    config.write_text(TINY_TOML)
    argv = ["run", "--env", "continuum", "--algo", "dqn", "--preset", "tiny", "--config"]
    argv += [str(config), "--db", f"sqlite:///{tmp_path / 'r.db'}", "-q", "--dry-run"]
    res = CliRunner().invoke(
        app, [*argv, "--set", "presets.tiny.domains.continuum.algos.dqn.reward_scale=-1"]
    )
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.stderr
    assert "algos.dqn] reward_scale must be > 0, got -1" in lines[0]
    ok = CliRunner().invoke(
        app, [*argv, "--set", "presets.tiny.domains.continuum.algos.dqn.reward_scale=0.1"]
    )
    assert ok.exit_code == 0, ok.stderr


def test_the_schema_accepts_training_keys_in_algorithm_tables():
    raw = {
        "algos": {"dqn": {"lr": 5e-4, "double_q": True}},
        "domains": {"urban": {"algos": {"dqn": {"hidden": [32]}}}},
        "presets": {
            "strong": {
                "algos": {"two-dqn": {"n_step": 3, "design_seeds": ["0-4"]}},
                "domains": {"navigation": {"algos": {"dqn": {"reward_scale": 0.01}}}},
            }
        },
    }
    assert problems(raw, schema_spec()) == []
    schema = json_schema(schema_spec())["$defs"]
    for layer in ("AlgoLayer", "PresetAlgoLayer"):
        props = schema[layer]["properties"]
        assert props["reward_scale"]["exclusiveMinimum"] == 0.0
        assert props["q_loss"]["enum"] == ["huber", "mse"]
        assert "mask_bellman" in props
    assert "design_seeds" not in schema["AlgoLayer"]["properties"]  # preset tables only
