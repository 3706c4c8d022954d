"""Numbers that are not results say so: the quick preset's tables and evaluations, and a
masked cell whose mask falls back on most decisions."""

from __future__ import annotations

import json

import pytest

from safecli.core.result_flags import SMOKE_NOTE, mask_falls_back
from safecli.store import runs as store
from safecli.store.engine import make_engine


def _cell_db(tmp_path, preset: str, fallback: float):
    engine = make_engine(f"sqlite:///{tmp_path / f'{preset}.db'}")
    for algo, theta, rate in (("dqn", None, None), ("two-dqn", 0.99, fallback)):
        ids = store.register_runs(
            engine, config_hash=f"h-{algo}", seeds=[0, 1, 2], env="continuum", algo=algo,
            theta=theta, preset=preset, config_json=json.dumps({"algo": algo}),
            total_steps=10, provenance={},
        )  # fmt: skip
        store.claim_runs(engine, list(ids.values()), "me:1")
        rows = [
            dict(run_id=i, step=10, phase="final", stage=1, episodes=20, goal=10, unsafe=2,
                 timeout=8, started_terminal=0, return_mean=0.1 * s, mask_fallback_rate=rate)
            for s, i in ids.items()
        ]  # fmt: skip
        store.upsert_metrics(engine, rows)
        store.finish_runs(engine, list(ids.values()), 1.0, "me:1")
    return engine


@pytest.mark.parametrize("rate", [0.5, 0.51, 1.0, None, float("nan")])
def test_falls_back_means_more_than_half_the_decisions(rate):
    assert mask_falls_back(rate) == (rate is not None and rate == rate and rate > 0.5)


def test_quick_table_says_smoke_test_in_markdown_html_and_terminal(tmp_path):
    from rich.console import Console

    from safecli.report.html import table1_html
    from safecli.report.table1 import table1_frame, to_markdown
    from safecli.report.table1_rich import rich_tables

    df = table1_frame(_cell_db(tmp_path, "quick", fallback=1.0))
    console = Console(record=True, width=200)
    for item in rich_tables(df):
        console.print(item)
    from html import unescape

    for text in (to_markdown(df), unescape(table1_html(df)), console.export_text()):
        assert SMOKE_NOTE in text
        assert "Two-DQN on Continuum World (100 %)" in text and "mask_fallback_rate > 0.5" in text


def test_a_paper_table_with_a_working_mask_carries_no_flag(tmp_path):
    from safecli.report.table1 import table1_frame, to_markdown

    text = to_markdown(table1_frame(_cell_db(tmp_path, "paper", fallback=0.02)))
    assert SMOKE_NOTE not in text and "falls back" not in text


def test_evaluate_of_a_quick_run_says_smoke_test(tmp_path):
    from tests.conftest import TINY_TOML, run_cli

    config = tmp_path / "experiments.toml"
    config.write_text(TINY_TOML.replace("[presets.tiny]", "[presets.quick]"))
    db = f"sqlite:///{tmp_path / 'q.db'}"
    trained = run_cli(
        "run", "--env", "continuum", "--algo", "dqn", "--preset", "quick", "--seeds", "1",
        "--config", str(config), "--db", db, "-q",
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr
    res = run_cli("evaluate", "1", "--episodes", "5", "--db", db)
    assert res.returncode == 0, res.stderr
    assert f"safecli: note: {SMOKE_NOTE}" in res.stderr
