"""One row per algorithm, one row per domain: a toy algorithm (tests/toy_algorithm.py plus
one row) and a toy domain (one row) show up in every list, table and figure."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import matplotlib.figure
import pytest
from matplotlib.text import Text

from safecli import algorithms
from safecli.algorithms import AlgorithmSpec
from safecli.config import AlgoSettings
from safecli.core.trainer import CONTRACT
from safecli.domains import registry as domain_registry

TOY_ALGO = AlgorithmSpec(
    name="toy-dqn",
    trainer_path="tests.toy_algorithm:ToyDQN",
    label="Toy DQN",
    colour="tab:pink",
    table_order=9,
    plot_order=9,
    masked=False,
    blocks=(),
    description="a toy algorithm: one module and one row",
)
TOY_DOMAIN = dataclasses.replace(
    domain_registry.DOMAINS["continuum"],
    name="toyworld",
    title="Toy World",
    gym_id="safecli/ToyWorld-v0",  # not registered with gymnasium: Figure 2 says so
    figures=("fig2", "fig3", "fig4"),
    has_model=False,
)
TOML = """
[defaults]
hidden = [16, 16]
train_steps = 200
learning_starts = 50
checkpoint_every = 100
buffer_size = 500
batch_size = 16
target_update = 50
eval_episodes = 2
final_episodes = 4
seeds = 2
thetas = [0.9]

[algos.toy-dqn]

[presets.tiny]
"""


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(algorithms.ALGORITHMS, TOY_ALGO.name, TOY_ALGO)
    monkeypatch.setitem(domain_registry.DOMAINS, TOY_DOMAIN.name, TOY_DOMAIN)


@pytest.fixture
def toy_db(toy, tmp_path):
    import safecli

    config = tmp_path / "experiments.toml"
    config.write_text(TOML)
    db = tmp_path / "toy.db"
    runs = safecli.train("toyworld", "toy-dqn", seeds=2, preset="tiny", db=db, config=config)
    assert [r.status for r in runs] == ["finished", "finished"]
    return db


def _figure_texts(monkeypatch) -> list[list[str]]:
    """Every text of each figure saved from now on (titles, legends, panel notes)."""
    seen: list[list[str]] = []
    original = matplotlib.figure.Figure.savefig

    def savefig(fig, path, *a, **kw):
        seen.append([t.get_text() for t in fig.findobj(Text)])
        return original(fig, path, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    return seen


def test_every_row_is_consistent():
    names = {f.name for f in dataclasses.fields(AlgoSettings)}
    for spec in algorithms.ALGORITHMS.values():
        assert set(spec.knobs) <= names, spec.name  # a knob is a real setting
        assert spec.installed(), spec.name
        missing = [m for m in CONTRACT if not callable(getattr(spec.trainer_cls, m, None))]
        assert not missing, (spec.name, missing)  # the runner's `Trainer` contract
    orders = [s.table_order for s in algorithms.ALGORITHMS.values()]
    assert len(set(orders)) == len(orders)


def test_toy_algorithm_is_in_the_cli_lists_and_config_validation(toy, tmp_path):
    from typer.testing import CliRunner

    from safecli.algorithms import algorithm_names, get_algorithm
    from safecli.cli import app
    from safecli.config import load_experiments

    assert "toy-dqn" in algorithm_names()
    assert get_algorithm("toy-dqn").trainer_cls.__name__ == "ToyDQN"
    assert get_algorithm("toy-dqn").description == TOY_ALGO.description
    listed = CliRunner().invoke(app, ["algos", "--json"])
    assert listed.exit_code == 0, listed.output
    assert {"name": "toy-dqn", "masked": False, "description": TOY_ALGO.description} in (
        json.loads(listed.output)
    )
    domains = CliRunner().invoke(app, ["envs", "--json"])
    assert "toyworld" in {r["name"] for r in json.loads(domains.output)}
    config = tmp_path / "experiments.toml"
    config.write_text(TOML)
    load_experiments(config)  # [algos.toy-dqn] is a known table now
    config.write_text(TOML.replace("toy-dqn", "toy-dqm"))
    with pytest.raises(Exception, match=r"\[algos.toy-dqm\]: unknown algorithm"):
        load_experiments(config)


def test_toy_algorithm_and_domain_reach_table1_and_the_figures(toy_db, tmp_path, monkeypatch):
    from safecli.report import render
    from safecli.store.engine import make_engine

    texts = _figure_texts(monkeypatch)
    engine = make_engine(f"sqlite:///{toy_db}", create=False)
    try:
        md = render("table1", engine, tmp_path, ["md", "json"])
        for fig in ("fig2", "fig3", "fig4"):
            render(fig, engine, tmp_path)
    finally:
        engine.dispose()
    assert "return: Toy DQN" in md and "unsafe %: Toy DQN" in md  # the table's label
    assert "| Toy World |" in (tmp_path / "table1.md").read_text()  # its display name
    rows = json.loads((tmp_path / "table1.json").read_text())
    assert {(r["env"], r["algo"]) for r in rows} == {("toyworld", "toy-dqn")}
    fig2, fig3, fig4 = (" | ".join(t) for t in texts[::2])  # png and pdf: one each
    assert "Toy World" in fig2
    for fig in (fig3, fig4):
        assert "Toy World" in fig and "Toy DQN" in fig


def test_every_knob_belongs_to_exactly_one_block():
    """A knob is declared once: in one block, which the rows that read it name."""
    from safecli.algorithms import KNOB_BLOCKS

    declared = [f.name for block in KNOB_BLOCKS for f in dataclasses.fields(block)]
    assert len(declared) == len(set(declared))
    assert set(declared) == {f.name for f in dataclasses.fields(AlgoSettings)}
    for spec in algorithms.ALGORITHMS.values():
        assert len(spec.knobs) == len(set(spec.knobs)), spec.name


SHIELDED_TOY = dataclasses.replace(
    TOY_ALGO,
    name="toy-shield",
    masked=True,
    blocks=(algorithms.Penalty, algorithms.DeployRule),
    theta_sweep=True,
    plot_order=10,
    table_order=10,
)


@pytest.fixture
def shielded_toy(monkeypatch):
    monkeypatch.setitem(algorithms.ALGORITHMS, SHIELDED_TOY.name, SHIELDED_TOY)


def test_a_toy_row_is_in_the_schema_validation_and_lists(toy, shielded_toy, tmp_path):
    from safecli.config import expand_runs, load_experiments, schema_spec
    from safecli.config.schema import json_schema
    from safecli.config.sweep import reads

    schema = json_schema(schema_spec())
    assert "toy-shield" in schema["$defs"]["Algorithms"]["properties"]
    assert "toy-shield" in algorithms.theta_sweep_algorithms()
    assert "toy-shield" in algorithms.masked_algorithms()
    assert reads("toy-shield", "penalty") and not reads("toy-shield", "budget")
    config = tmp_path / "experiments.toml"
    config.write_text(TOML + "[algos.toy-shield]\npenalty = 5.0\n")
    (spec,) = expand_runs(load_experiments(config), ["continuum"], ["toy-shield"], "tiny")
    assert spec.identity()["algo_settings"] == {"penalty": 5.0}  # its blocks, nothing else
    config.write_text(TOML + "[algos.toy-shield]\npenalty = -1.0\n")
    with pytest.raises(Exception, match=r"\[algos.toy-shield\] penalty must be >= 0"):
        load_experiments(config)


def test_sweep_theta_trains_what_figure_7_plots():
    """One row attribute says both: `sweep-theta`'s default algorithms are the curves of
    the θ figure, and no curve is drawn that the sweep never trains."""
    assert algorithms.theta_sweep_algorithms() == ("dqn", "vi-dqn", "two-dqn")


def test_an_algorithm_that_needs_a_model_applies_to_the_domains_with_one():
    from safecli.groundtruth import has_ground_truth

    vi = algorithms.ALGORITHMS["vi-dqn"]
    for name, domain in domain_registry.DOMAINS.items():
        assert domain.has_model == has_ground_truth(name), name  # the row says it truly
        assert vi.applies_to(name, domain.has_model) == domain.has_model, name


NAME_TEST = re.compile(
    r"""[=!]= ?["'](dqn|two-dqn|joint-dqn|vi-dqn|tabular-safety|penalty-dqn|"""
    r"""lagrangian-dqn|deploy-shield)["']"""
)
# Where a name is still compared, and why it is not a question for the row: the training
# figure's stage-1 panel and its caption are about Two-DQN by name (the deploy shield shares
# that stage 1, and drawing it there too would need a caption of its own).
NAME_TESTS_LEFT = {"safecli/report/fig_training.py": 3}


def test_the_package_asks_the_row_not_the_name():
    root = Path(__file__).resolve().parents[1]
    found: dict[str, int] = {}
    for path in sorted((root / "safecli").rglob("*.py")):
        rel = str(path.relative_to(root))
        if rel == "safecli/algorithms.py":
            continue
        hits = len(NAME_TEST.findall(path.read_text()))
        if hits:
            found[rel] = hits
    assert found == NAME_TESTS_LEFT
