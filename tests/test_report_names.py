"""One display name per algorithm and per domain in the tables a reader sees (Markdown,
LaTeX, the terminal's), the figures' labels; CSV and JSON keep the keys."""

from __future__ import annotations

import json

import pandas as pd
from rich.console import Console

from safecli.domains.registry import DOMAINS
from safecli.report.names import domain_title, name_algorithms
from safecli.report.table1 import table1_frame, to_csv, to_json, to_latex, to_markdown
from safecli.report.table1_rich import rich_tables
from safecli.store import runs as store
from safecli.store.engine import make_engine


def test_tables_name_algorithms_as_the_figures_do():
    assert name_algorithms("two-dqn < dqn") == "Two-DQN < DQN"
    assert name_algorithms("joint-dqn unsafe % at test") == "Joint-DQN unsafe % at test"
    assert name_algorithms("dqns and xdqn stay") == "dqns and xdqn stay"


def test_every_domain_has_its_own_display_name():
    titles = [domain_title(env) for env in DOMAINS]
    assert len(set(titles)) == len(titles) and not set(titles) & set(DOMAINS)
    assert domain_title("continuum") == "Continuum World"
    assert domain_title("removed-domain") == "removed-domain"  # stored runs of a gone one


def _table(tmp_path) -> pd.DataFrame:
    engine = make_engine(f"sqlite:///{tmp_path / 'names.db'}")
    for algo, theta in (("dqn", None), ("two-dqn", 0.99)):
        ids = store.register_runs(
            engine, config_hash=f"h-{algo}", seeds=[0, 1, 2], env="continuum", algo=algo,
            theta=theta, preset="paper", config_json=json.dumps({"algo": algo}),
            total_steps=10, provenance={},
        )  # fmt: skip
        store.claim_runs(engine, list(ids.values()), "me:1")
        rows = [
            dict(run_id=i, step=10, phase="final", stage=1, episodes=20, goal=10, unsafe=2,
                 timeout=8, started_terminal=0, return_mean=0.1 * s)
            for s, i in ids.items()
        ]  # fmt: skip
        store.upsert_metrics(engine, rows)
        store.finish_runs(engine, list(ids.values()), 1.0, "me:1")
    df = table1_frame(engine)
    tabular = df[df["algo"] == "dqn"].assign(algo="tabular-safety", env="subhunt")
    return pd.concat([df, tabular], ignore_index=True)


def test_table1_names_domains_for_readers_and_keeps_keys_for_scripts(tmp_path):
    df = _table(tmp_path)
    console = Console(record=True, width=200)
    for item in rich_tables(df):
        console.print(item, markup=not isinstance(item, str))
    md, tex, terminal = to_markdown(df), to_latex(df), console.export_text()
    for text in (md, tex, terminal):
        assert "Continuum World" in text and "Two-DQN" in text
        assert "continuum" not in text and "two-dqn" not in text
    assert "| Continuum World |" in md and "tabular P_safe on Sub Hunt" in md
    assert r"Sub Hunt & tabular P\_safe" in tex  # LaTeX's special characters escaped
    for machine in (to_csv(df), to_json(df)):
        assert "continuum" in machine and "two-dqn" in machine
        assert "Continuum World" not in machine and "Two-DQN" not in machine
