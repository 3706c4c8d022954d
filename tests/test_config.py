from pathlib import Path

import pytest

from safecli.config import ConfigError, expand_runs, load_experiments

REPO = Path(__file__).resolve().parents[1]


def test_shipped_config_loads_with_both_presets():
    exp = load_experiments(REPO / "experiments.toml")
    assert {"quick", "paper"} <= set(exp.preset_names())
    paper = exp.train_settings("continuum", "paper")
    assert paper.eval_episodes == 100 and paper.final_episodes == 10000


def test_layers_merge_in_order(tiny_config):
    exp = load_experiments(tiny_config)
    s = exp.train_settings("continuum", "tiny")
    assert s.hidden == (32, 32) and s.train_steps == 600 and s.thetas == (0.9,)


def test_unknown_key_names_key_and_file(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text("[defaults]\nlearning_rate = 0.1\n[presets.a]\n")
    with pytest.raises(ConfigError, match=r"e.toml.*learning_rate"):
        load_experiments(p)


def test_wrong_type_names_key(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text('[defaults]\nbatch_size = "big"\n[presets.a]\n')
    with pytest.raises(ConfigError, match="batch_size"):
        load_experiments(p)


def test_malformed_toml_is_config_error(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text("[defaults\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_experiments(p)


def test_theta_outside_unit_interval_rejected(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text("[defaults]\nthetas = [1.5]\n[presets.a]\n")
    with pytest.raises(ConfigError, match="θ must be in"):
        load_experiments(p)


def test_unmasked_algorithms_get_no_theta(tiny_config):
    exp = load_experiments(tiny_config)
    specs = expand_runs(exp, ["continuum"], ["dqn", "two-dqn"], "tiny", [0.9, 0.95])
    assert [(s.algo, s.theta) for s in specs] == [
        ("dqn", None),
        ("two-dqn", 0.9),
        ("two-dqn", 0.95),
    ]


def test_hash_ignores_other_algorithms_knobs(tmp_path):
    base = "[defaults]\n[presets.a]\n"
    a = tmp_path / "a.toml"
    b = tmp_path / "b.toml"
    a.write_text(base)
    b.write_text(base + "[algos.joint-dqn]\nlambda_safe = 3.0\n")
    ha = expand_runs(load_experiments(a), ["continuum"], ["two-dqn"], "a", [0.99])[0].config_hash
    hb = expand_runs(load_experiments(b), ["continuum"], ["two-dqn"], "a", [0.99])[0].config_hash
    assert ha == hb


def test_a_later_knob_at_its_default_leaves_hashes_alone(tmp_path):
    base = "[defaults]\n[presets.a]\n"
    plain, same, other = (tmp_path / f"{n}.toml" for n in ("plain", "same", "other"))
    plain.write_text(base)
    same.write_text(base + '[algos.two-dqn]\nsafety_loss = "squared"\n')
    other.write_text(base + '[algos.two-dqn]\nsafety_loss = "cross-entropy"\n')
    hashes = [
        expand_runs(load_experiments(p), ["continuum"], ["two-dqn"], "a", [0.99])[0].config_hash
        for p in (plain, same, other)
    ]
    assert hashes[0] == hashes[1] != hashes[2]


@pytest.mark.parametrize(
    "body,match",
    [
        ('safety_loss = "log"', "safety_loss must be one of"),
        ('safety_loss = "cross-entropy"\nsigmoid = false', "needs sigmoid"),
        ("safety_n_step = 0", r"safety_n_step must be in \[1, 1000\]"),
        ("safety_n_step_after_goals = -1", r"safety_n_step_after_goals must be in \[0, 10\^9\]"),
    ],
)
def test_bad_safety_loss_rejected(tmp_path, body, match):
    p = tmp_path / "e.toml"
    p.write_text(f"[defaults]\n[algos.two-dqn]\n{body}\n[presets.a]\n")
    with pytest.raises(ConfigError, match=match):
        load_experiments(p)
