"""benchmarks/reproduction_time.py keeps working as the trainers change: it runs every job
of a domain shrunk, prints one JSON row per job and a summary, and schedules jobs sanely."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "reproduction_time.py"


def _module():
    spec = importlib.util.spec_from_file_location("reproduction_time", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


def test_list_schedule_is_longest_first_on_free_workers():
    schedule = _module().list_schedule
    assert schedule([3.0, 3.0, 2.0, 2.0, 2.0], 2) == 7.0  # 3+2+2 | 3+2
    assert schedule([5.0, 1.0, 1.0], 2) == 5.0
    assert schedule([1.0, 1.0, 1.0], 1) == 3.0


def test_projects_every_job_of_a_domain(tmp_path):
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--envs", "continuum", "--seeds", "1",
         "--fraction", "0.0005", "--model-dir", str(tmp_path),
         "--reference-db", f"sqlite:///{ROOT / 'reports' / 'design' / 'paper.db'}"],
        capture_output=True, text=True, check=True, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    ).stdout.splitlines()  # fmt: skip
    rows, summary = [json.loads(line) for line in out[:-1]], json.loads(out[-1])
    assert [r["algo"] for r in rows] == ["dqn", "two-dqn", "joint-dqn", "vi-dqn"]
    for r in rows:
        assert r["projected_s_1_seeds"] > 0
        assert r["projected_s_5_seeds"] > 0  # the reference database's seed count
        assert r["reference_wall_s_5_seeds"] > 0
    assert summary["jobs"] == 4 and summary["seeds_per_cell"] == 1
    longest = max(r["projected_s_1_seeds"] for r in rows) / 60
    assert longest <= summary["projected_wall_minutes"] <= summary["core_minutes"]
