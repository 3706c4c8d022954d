"""index.html layout helpers: neutral vs problem notes, the run table, bold best cells."""

from __future__ import annotations

import pandas as pd

from safecli.report.html import _best_cells, _note, _run_table, _seed_intervals, table1_html


def test_notes_are_red_only_for_problems():
    assert "problem" not in _note("no Sub Hunt runs in this database")
    assert "problem" in _note("no value-iteration solution: FileNotFoundError: missing")


def test_run_table_has_no_microsecond_timestamps():
    detail = pd.DataFrame(
        {
            "run_id": [1],
            "env": ["subhunt"],
            "algo": ["dqn"],
            "theta": [float("nan")],
            "seed": [0],
            "status": ["finished"],
            "git_commit": ["abcdef0123456789"],
            "git_dirty": [False],
            "host": ["h"],
            "started_at": [pd.Timestamp("2026-01-02 03:04:05.123456")],
            "finished_at": [pd.Timestamp("2026-01-02 04:05:06.654321")],
            "wall_seconds": [3671.26],
        }
    )
    html = _run_table(detail).to_html(index=False)
    assert "2026-01-02 03:04 UTC" in html and ".123456" not in html and "05.1" not in html
    assert "3671 s" in html and "abcdef0123" in html and "—" in html and ">no<" in html


def test_best_cells_bold_and_per_seed_intervals():
    row = dict(
        preset="paper",
        env="subhunt",
        theta=None,
        return_ci=None,
        unsafe_ci=None,
        seeds=3,  # 3+: no "n < 3" note beside the bold mean
        seeds_planned=3,
        episodes=200,
        partial=False,
        unsafe_wilson_per_seed=[[0.1, 2.0], [0.5, 3.0]],
    )
    df = pd.DataFrame(
        [
            {**row, "algo": "dqn", "return_mean": 10.0, "unsafe_pct": 5.0},
            {**row, "algo": "two-dqn", "theta": 0.99, "return_mean": 12.0, "unsafe_pct": 1.0},
            {
                **row,
                "algo": "joint-dqn",
                "theta": 0.99,
                "return_mean": 99.0,
                "unsafe_pct": 0.0,
                "partial": True,
            },  # partial cells never win
        ]
    )
    assert _best_cells(df) == {("subhunt", "two-dqn", "return"), ("subhunt", "two-dqn", "unsafe")}
    html = table1_html(df)
    assert html.count("<b>") == 2 and "<b>12.000</b>" in html
    assert "<details><summary>2 seeds</summary>" in _seed_intervals(next(df.itertuples()))
    assert "class='scroll'" in html
