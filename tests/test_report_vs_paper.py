"""`report vs-paper`: the paper's Table 1 beside ours, every cell of the paper listed."""

from __future__ import annotations

import json

import pandas as pd

from safecli.report import vs_paper


def _row(env, algo, ret, unsafe, seeds=20, diff=None):
    return {
        "preset": "paper", "env": env, "algo": algo, "return_mean": ret,
        "return_ci": [ret - 0.1, ret + 0.1], "unsafe_pct": unsafe,
        "unsafe_ci": [max(0.0, unsafe - 0.1), unsafe + 0.1], "seeds": seeds,
        "episodes": seeds * 10_000, "unsafe_diff_dqn": diff,
        "unsafe_diff_dqn_ci": None if diff is None else [diff - 0.2, diff + 0.2],
    }  # fmt: skip


def test_every_paper_cell_is_listed_and_ours_sit_beside_it(tmp_path):
    table = pd.DataFrame(
        [
            _row("continuum", "dqn", 5.885, 4.05),
            _row("continuum", "two-dqn", 3.919, 0.26, diff=-3.79),
            _row("continuum", "vi-dqn", 5.715, 1.43, diff=-2.62),
        ]
    )
    text, files = vs_paper.write_vs_paper(table, tmp_path)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(rows) == 1 + 12 + 1  # header, the paper's 12 cells, our VI-DQN
    two = next(line for line in rows if "Two-DQN" in line and "Continuum" in line)
    assert (
        "| 5.674 | 3.919 [3.819, 4.019] | 0.07 | 0.26 [0.16, 0.36] | -3.79 [-3.99, -3.59] |" in two
    )
    assert "| 20 × 10000 |" in two
    urban = next(line for line in rows if "Urban" in line and "DQN" in line)
    assert "not run" in urban  # a cell the paper has and this database does not
    record = json.loads((tmp_path / "vs_paper.json").read_text())
    assert record["preset"] == "paper" and len(record["cells"]) == 13
    assert {f.name for f in files} == {"vs_paper.md", "vs_paper.json"}


def test_an_empty_database_lists_the_paper_alone(tmp_path):
    text, _ = vs_paper.write_vs_paper(pd.DataFrame(), tmp_path)
    assert sum("not run" in line for line in text.splitlines()) == 12
