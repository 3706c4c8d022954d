"""Numbers unchanged bit for bit: small runs of every algorithm × domain against a fixture
recorded on earlier code (tests/fixtures/bitwise.py)."""

from __future__ import annotations

import json
import os

from tests.conftest import REPO
from tests.fixtures import bitwise


def test_small_runs_match_the_recorded_fixture(tmp_path):
    recorded = json.loads(bitwise.FIXTURE.read_text())
    full = os.environ.get("SAFECLI_BITWISE_FULL") == "1"
    cases = [c for c in bitwise.CASES if full or c not in bitwise.SLOW_CASES]
    got = bitwise.digests(tmp_path, cases)
    expected = {k: v for k, v in recorded.items() if tuple(k.split("/")[:2]) in set(cases)}
    assert set(got) == set(expected)
    differ = sorted(k for k in got if got[k] != expected[k])
    assert not differ, f"runs whose numbers changed: {differ}"


def test_paper_width_runs_match_their_fixture(tmp_path):
    """The paper's 64-wide layers and 64-row minibatches: the GEMM layouts every real run
    takes (a layout that rounds differently passes the tiny fixture and fails here)."""
    recorded = json.loads(bitwise.WIDE_FIXTURE.read_text())
    got = bitwise.digests(tmp_path, bitwise.WIDE_CASES, "wide")
    assert set(got) == set(recorded)
    differ = sorted(k for k in got if got[k] != recorded[k])
    assert not differ, f"runs whose numbers changed: {differ}"


def test_the_fixture_covers_every_algorithm_and_domain():
    from safecli.config import ALGORITHMS

    recorded = json.loads(bitwise.FIXTURE.read_text())
    algos = {k.split("/")[1] for k in recorded}
    envs = {k.split("/")[0] for k in recorded}
    assert algos == set(ALGORITHMS)
    assert {"subhunt", "continuum", "navigation", "urban"} <= envs


def test_paper_db_re_renders_the_committed_table1(tmp_path):
    """reports/table1.md is what `safecli report table1 --db reports/paper.db` writes."""
    from safecli.report import render
    from safecli.store.engine import make_engine

    engine = make_engine(f"sqlite:///{REPO / 'reports' / 'paper.db'}", create=False)
    try:
        render("table1", engine, tmp_path, ["md"])
    finally:
        engine.dispose()
    assert (tmp_path / "table1.md").read_text() == (REPO / "reports" / "table1.md").read_text()
