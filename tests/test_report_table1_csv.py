"""Table 1 as CSV: empty cells for missing values (no ``null``), numbers at the precision
the Markdown table prints, one newline at the end."""

from __future__ import annotations

import csv
import io

from safecli.report.table1 import table1_frame, to_csv
from tests.test_unsafe_metric import engine  # noqa: F401  (fixture: three DQN seeds)


def test_csv_has_no_null_no_float_noise_and_one_final_newline(engine):  # noqa: F811
    df = table1_frame(engine)
    df["return_mean"] = 1 / 3  # 0.333… must come out at the Markdown's 3 decimals
    text = to_csv(df)
    assert "null" not in text and "nan" not in text.lower()
    assert text.endswith("\n") and not text.endswith("\n\n")
    row = next(csv.DictReader(io.StringIO(text)))
    assert row["return_mean"] == "0.333"
    assert row["unsafe_pct"] == "15.0"
    assert row["return_diff_dqn"] == ""  # DQN has no difference from itself
    assert row["seed_unsafe_pct"] == '{"0": 10.0, "1": 15.0, "2": 20.0}'
