"""Each setting's bound is declared once (safecli.core.bounds) and holds on every path a value
arrives by: experiments.toml, ``--set``, ``sweep --param``, the Python API and the options
of `evaluate` / `watch`. Out of bound: one line naming the setting and its bound, exit 2,
nothing created."""

from __future__ import annotations

import math
import typing
from pathlib import Path

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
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
from safecli.config.schema import file_model
from safecli.config.sweep import parse_values
from safecli.core.bounds import THETA, Bound, bounds

TINY = """
[defaults]
hidden = [16]
train_steps = 300
learning_starts = 50
checkpoint_every = 100
buffer_size = 1000
target_update = 100
eval_episodes = 5
final_episodes = 20
seeds = 1
thetas = [0.9]

[algos.two-dqn]
{algo}
[presets.tiny]
[presets.tiny.defaults]
{defaults}
"""


def _numeric(cls: type) -> dict[str, tuple[type, Bound]]:
    """The scalar number fields of ``cls`` with their bounds."""
    hints = typing.get_type_hints(cls)
    out = {}
    for name, bound in bounds(cls).items():
        kind = next(
            (t for t in (int, float) if t in (hints[name], *typing.get_args(hints[name]))), None
        )
        scalar = typing.get_origin(hints[name]) is not tuple and hints[name] is not bool
        if kind is not None and scalar and bound.choices is None:
            out[name] = (kind, bound)
    return out


NUMERIC = {**_numeric(TrainSettings), **_numeric(AlgoSettings)}
TRAIN_FIELDS = set(_numeric(TrainSettings))


def test_every_integer_setting_has_an_upper_bound():
    unbounded = [n for n, (kind, b) in NUMERIC.items() if kind is int and b.le is None]
    assert not unbounded


@st.composite
def out_of_bound(draw):
    """(field, value, its TOML text) with the value outside the field's declared bound."""
    name = draw(st.sampled_from(sorted(NUMERIC)))
    kind, b = NUMERIC[name]
    low = b.ge if b.ge is not None else b.gt
    high = b.le if b.le is not None else b.lt
    options = []
    if low is not None:
        below = low - 1 if kind is int else (low - 1e-6 if b.ge is not None else low)
        options.append(st.just(below))
    if high is not None:
        above = high + 1 if kind is int else (high + 1e-6 if b.le is not None else high)
        options.append(st.integers(int(above), 10**30) if kind is int else st.just(above))
    if kind is float:
        options.append(st.sampled_from([math.inf, -math.inf, math.nan]))
    value = draw(st.one_of(options))
    text = str(value).lower().replace("infinity", "inf") if kind is float else str(value)
    return name, value, {"inf": "inf", "-inf": "-inf", "nan": "nan"}.get(text, text)


def _config(tmp_path: Path, name: str = "", text: str = "") -> Path:
    line = f"{name} = {text}" if name else ""
    in_train = name in TRAIN_FIELDS
    path = tmp_path / "e.toml"
    path.write_text(TINY.format(defaults=line if in_train else "", algo="" if in_train else line))
    return path


def _said(message: str, name: str) -> bool:
    return name in message and ("must be" in message)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(case=out_of_bound())
def test_the_file_refuses_a_value_out_of_its_bound(tmp_path_factory, case):
    name, _, text = case
    with pytest.raises(ConfigError) as e:
        load_experiments(_config(tmp_path_factory.mktemp("f"), name, text))
    assert _said(str(e.value), name), str(e.value)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(case=out_of_bound())
def test_set_refuses_a_value_out_of_its_bound(tmp_path_factory, case):
    name, _, text = case
    table = "defaults" if name in TRAIN_FIELDS else "algos.two-dqn"
    with pytest.raises(ConfigError) as e:
        load_experiments(_config(tmp_path_factory.mktemp("s")), [f"{table}.{name}={text}"])
    assert _said(str(e.value), name), str(e.value)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(case=out_of_bound())
def test_sweep_param_refuses_a_value_out_of_its_bound(case):
    name, _, text = case
    assume(name != "seeds")  # not a sweep knob: it says which runs exist
    with pytest.raises(ConfigError) as e:
        parse_values(name, [text])
    assert _said(str(e.value), name), str(e.value)


@given(case=out_of_bound())
@settings(max_examples=40, deadline=None, derandomize=True, database=None)
def test_the_declared_bound_refuses_what_the_schema_refuses(case):
    """The pydantic model is built from the same declaration: it refuses the same values."""
    name, value, _ = case
    layer = (
        {"defaults": {name: value}} if name in TRAIN_FIELDS else {"algos": {"dqn": {name: value}}}
    )
    with pytest.raises(ValidationError):
        file_model(schema_spec()).model_validate({**layer, "presets": {"a": {}}})
    assert NUMERIC[name][1].problem(value)


def test_json_schema_states_each_declared_bound():
    schema = file_model(schema_spec()).model_json_schema()
    for layer, cls in (("TrainLayer", TrainSettings), ("AlgoLayer", AlgoSettings)):
        props = schema["$defs"][layer]["properties"]
        for name, (_, b) in _numeric(cls).items():
            shown = props[name].get("anyOf", [props[name]])[0]
            for key, word in (("ge", "minimum"), ("le", "maximum"), ("gt", "exclusiveMinimum")):
                if getattr(b, key) is not None:
                    assert shown[word] == getattr(b, key), (name, key)


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--env", "continuum", "--algo", "dqn", "--set", f"defaults.train_steps={10**20}"],
        [
            "run",
            "--env",
            "continuum",
            "--algo",
            "dqn",
            "--set",
            "presets.tiny.defaults.seeds=100000000000",
        ],
        [
            "run",
            "--env",
            "continuum",
            "--algo",
            "two-dqn",
            "--set",
            "algos.two-dqn.lambda_safe=nan",
        ],
        ["sweep", "continuum", "--param", "lr", "--values", "inf", "--algos", "dqn"],
        ["sweep", "continuum", "--param", "reward_scale", "--values", "nan", "--algos", "dqn"],
        ["sweep", "continuum", "--param", "train_steps", "--values", str(10**20), "--algos", "dqn"],
        ["sweep", "continuum", "--param", "penalty", "--values", "-inf", "--algos", "penalty-dqn"],
    ],
)
def test_training_commands_refuse_a_bad_setting_and_create_nothing(tmp_path, argv):
    config = _config(tmp_path)
    db = tmp_path / "r.db"  # in an existing folder: only the bad setting is refused
    argv = [*argv, "--preset", "tiny", "--config", str(config), "--db", f"sqlite:///{db}", "-q"]
    res = CliRunner().invoke(app, argv, env={"SAFECLI_RESULTS": str(tmp_path / "res")})
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1 and "must be" in lines[0], res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.toml"]


@pytest.mark.parametrize(
    "argv,named",
    [
        (["evaluate", "1", "--eval-seed", "-1"], "--eval-seed"),
        (["evaluate", "1", "--eval-seed", str(2**64 + 1)], "--eval-seed"),
        (["evaluate", "1", "--episodes", str(10**12)], "--episodes"),
        (["evaluate", "1", "--episodes", "0"], "--episodes"),
        (["evaluate", str(2**63)], "run id"),
        (["watch", "1", "--episodes", "100000"], "--episodes"),
        (["watch", "1", "--eval-seed", "-5"], "--eval-seed"),
        (["runs", "rm", str(2**63), "--yes"], "run id"),
    ],
)
def test_finished_run_commands_check_options_before_anything(tmp_path, argv, named):
    db = tmp_path / "r.db"
    res = CliRunner().invoke(app, [*argv, "--db", f"sqlite:///{db}"])
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1 and named in lines[0], res.stderr
    assert not db.exists()


def test_api_refuses_a_seed_count_beyond_its_bound_before_creating_the_database(tmp_path):
    import safecli

    db = tmp_path / "r.db"
    with pytest.raises(ValueError, match="seeds must be between 1 and 1000"):
        safecli.train("continuum", "dqn", seeds=10**11, db=db, config=_config(tmp_path))
    assert not db.exists()


def test_api_refuses_a_bad_setting_of_the_file_before_creating_the_database(tmp_path):
    import safecli

    db = tmp_path / "r.db"
    config = _config(tmp_path, "grad_clip", "inf")
    with pytest.raises(ConfigError, match="grad_clip must be a finite number"):
        safecli.train("continuum", "dqn", preset="tiny", db=db, config=config)
    assert not db.exists()


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-0.0, max_value=1.0))
@settings(max_examples=50, deadline=None, derandomize=True, database=None)
def test_every_theta_in_the_unit_interval_is_accepted(theta):
    assert THETA.problem(theta) is None


def test_minus_zero_and_zero_are_one_theta_cell(tmp_path):
    exp = load_experiments(_config(tmp_path))
    specs = expand_runs(exp, ["continuum"], ["two-dqn"], "tiny", [-0.0, 0.0])
    assert len(specs) == 1 and math.copysign(1.0, specs[0].theta) == 1.0
    (zero,) = expand_runs(exp, ["continuum"], ["two-dqn"], "tiny", [0.0])
    assert specs[0].config_hash == zero.config_hash


def test_minus_zero_in_the_file_is_the_zero_cell(tmp_path):
    exp = load_experiments(_config(tmp_path))
    path = tmp_path / "b.toml"
    path.write_text(_config(tmp_path).read_text().replace("thetas = [0.9]", "thetas = [-0.0]"))
    (minus,) = expand_runs(load_experiments(path), ["continuum"], ["two-dqn"], "tiny")
    (zero,) = expand_runs(exp, ["continuum"], ["two-dqn"], "tiny", [0.0])
    assert minus.config_hash == zero.config_hash
