"""Numbers unchanged bit for bit: small runs of every algorithm × domain against fixtures
recorded on known-good code, one per numerics mode (tests/fixtures/bitwise.py).

The suite runs in ``$SAFECLI_NUMERICS`` (tests/conftest.py; default fast). The fast
mode's fixture exists per kind of CPU; the reproducible mode's holds on every x86 CPU and
is checked in a process of its own when the suite runs fast."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from safecli.core import numerics
from tests.conftest import REPO
from tests.fixtures import bitwise


def _recorded(mode: str, wide: bool = False) -> dict:
    path = bitwise.fixture_path(mode, wide)
    if not path.exists():
        pytest.skip(
            f"no {mode}-mode fixture for this kind of CPU ({numerics.cpu_kind()}): record "
            f"one with SAFECLI_NUMERICS={mode} python tests/fixtures/bitwise.py --record"
            + (" --wide" if wide else "")
        )
    return json.loads(path.read_text())


def _differ(got: dict, expected: dict) -> list[str]:
    assert set(got) == set(expected)
    return sorted(k for k in got if got[k] != expected[k])


def test_small_runs_match_the_recorded_fixture(tmp_path):
    recorded = _recorded(numerics.applied())
    full = os.environ.get("SAFECLI_BITWISE_FULL") == "1"
    cases = bitwise.CASES if full else bitwise.quick_cases()
    got = bitwise.digests(tmp_path, cases)
    expected = {k: v for k, v in recorded.items() if tuple(k.split("/")[:2]) in set(cases)}
    differ = _differ(got, expected)
    assert not differ, f"runs whose numbers changed: {differ}"


def test_paper_width_runs_match_their_fixture(tmp_path):
    """The paper's 64-wide layers and 64-row minibatches: the GEMM layouts every real run
    takes (a layout that rounds differently passes the tiny fixture and fails here)."""
    recorded = _recorded(numerics.applied(), wide=True)
    got = bitwise.digests(tmp_path, bitwise.WIDE_CASES, "wide")
    differ = _differ(got, recorded)
    assert not differ, f"runs whose numbers changed: {differ}"


def _digests_in_a_process(mode: str, *args: str) -> dict:
    env = {**os.environ, numerics.ENV_VAR: mode, "PYTHONPATH": str(REPO)}
    env.pop("MKL_CBWR", None)
    out = subprocess.run(
        [sys.executable, str(REPO / "tests" / "fixtures" / "bitwise.py"), *args],
        capture_output=True, text=True, env=env, timeout=900, check=True,
    )  # fmt: skip
    return json.loads(out.stdout)


def test_reproducible_mode_matches_its_cross_cpu_fixture():
    """The opt-in mode keeps its own fixture, recorded before the default became fast."""
    if numerics.applied() == "reproducible":
        pytest.skip("the suite runs in reproducible mode: the tests above checked it")
    recorded = _recorded("reproducible")
    cases = bitwise.quick_cases()
    got = _digests_in_a_process("reproducible", "--cases", "quick")
    expected = {k: v for k, v in recorded.items() if tuple(k.split("/")[:2]) in set(cases)}
    differ = _differ(got, expected)
    assert not differ, f"runs whose numbers changed under reproducible numerics: {differ}"


def test_the_same_command_twice_gives_the_same_numbers():
    """Same seed, same machine, same mode: two processes train the same numbers (the
    fast mode promises this on one machine, not across CPUs)."""
    cases = "continuum/dqn,navigation/joint-dqn"
    first = _digests_in_a_process(numerics.applied(), "--cases", cases)
    second = _digests_in_a_process(numerics.applied(), "--cases", cases)
    assert first == second


def test_the_two_modes_are_recorded_apart():
    """Each run's provenance names its mode, so a database mixing them can say so."""
    from safecli.core import provenance

    assert provenance.collect()["versions"]["numerics"] == numerics.applied()


@pytest.mark.parametrize(
    "path",
    [
        bitwise.fixture_path("reproducible"),
        *sorted(p for p in (bitwise.HERE / "bitwise_fast").glob("*.json") if "_wide" not in p.name),
    ],
    ids=lambda p: p.name,
)
def test_the_fixture_covers_every_algorithm_and_domain(path):
    from safecli.algorithms import ALGORITHMS

    recorded = json.loads(path.read_text())
    algos = {k.split("/")[1] for k in recorded}
    envs = {k.split("/")[0] for k in recorded}
    assert algos == set(ALGORITHMS)
    assert {"subhunt", "continuum", "navigation", "urban"} <= envs


def test_paper_db_re_renders_the_committed_table1(tmp_path):
    """reports/design/table1.md is what `safecli report table1` writes from
    reports/design/paper.db."""
    from safecli.report import render
    from safecli.store.engine import make_engine

    engine = make_engine(f"sqlite:///{REPO / 'reports' / 'design' / 'paper.db'}", create=False)
    try:
        render("table1", engine, tmp_path, ["md"])
    finally:
        engine.dispose()
    committed = REPO / "reports" / "design" / "table1.md"
    assert (tmp_path / "table1.md").read_text() == committed.read_text()
