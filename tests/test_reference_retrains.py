"""reports/design/paper.db re-trained from today's code: one of its runs, bit for bit.

paper.db (commit 3769aa6) was made on an AMD EPYC under MKL's own per-CPU kernel choice,
which the fast numerics mode (``MKL_CBWR=AUTO``) reproduces. So this check trains with
``--numerics fast`` and runs only on the CPU kind the reference was made on (AMD EPYC,
torch kernels at AVX2); on any other CPU MKL's own choice rounds differently
(docs/NUMERICS.md) and the test is skipped. Two runs were checked this way by hand
(Continuum DQN seed 1, Sub Hunt Two-DQN seed 0: every metric row equal); this keeps the
cheaper one checked.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import subprocess
import sys

import pytest

from safecli.core.metrics import METRIC_FIELDS
from tests.conftest import REPO

# The columns a run computes: its key and every metric but the wall clock.
COMPARED = ["step", "phase", *(f for f in METRIC_FIELDS if f != "wall_seconds")]
QUERY = (
    f"SELECT {', '.join('m.' + c for c in COMPARED)} FROM metrics m JOIN runs r ON r.id = m.run_id "
    "WHERE r.env = 'continuum' AND r.algo = 'dqn' AND r.seed = 1 ORDER BY m.phase, m.step"
)


def _rows(path) -> list[tuple]:
    # Read-only and immutable: the committed database must not gain a -wal or -shm file.
    uri = f"file:{path}?mode=ro&immutable=1"
    with contextlib.closing(sqlite3.connect(uri, uri=True)) as con:
        return con.execute(QUERY).fetchall()


def _reference_cpu() -> bool:
    from safecli.core import numerics

    seen = numerics.provenance()
    return (seen["cpu"] or "").startswith("AMD EPYC") and seen["torch_cpu_capability"] == "AVX2"


@pytest.mark.slow
def test_paper_db_continuum_dqn_seed_1_retrains_bit_for_bit(tmp_path, paper_toml):
    if not _reference_cpu():
        pytest.skip("not the reference's CPU kind (AMD EPYC, AVX2): MKL's own kernels differ")
    db = tmp_path / "check.db"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "safecli.cli", "run", "--numerics", "fast", "--preset", "paper"]
    cmd += ["--env"]
    cmd += ["continuum", "--algo", "dqn", "--seed", "1", "--config", str(paper_toml)]
    cmd += ["--db", f"sqlite:///{db}", "-q"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    reference = _rows(REPO / "reports" / "design" / "paper.db")
    assert len(reference) == 33  # 16 checkpoint evaluations, 16 rollout rows, the final
    assert _rows(db) == reference
    with contextlib.closing(sqlite3.connect(db)) as con:
        (versions,) = con.execute("SELECT versions_json FROM runs").fetchone()
    assert json.loads(versions)["mkl_cbwr_effective"] == "AUTO"  # the mode it claims
