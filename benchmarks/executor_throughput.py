"""Jobs per hour through each executor and store, on this machine, through the real CLI.

The same small sweep (Joint-DQN on Continuum World at several θ: one job per θ, 2 seeds
each) runs from an empty database through ``--executor local`` with one and with two
processes, and through ``--executor ray`` (a local instance); on SQLite, and on PostgreSQL
when ``--pg`` is given (a throwaway server from scripts/pg_test_server.sh, or
``$SAFECLI_TEST_PG_URL``). Wall time is the whole command, start-up included (importing
torch, starting Ray), because that is what a sweep costs; jobs/hour = jobs / wall × 3600.

    .venv/bin/python benchmarks/executor_throughput.py [--jobs 6] [--train-steps 1000] [--pg]

Prints one JSON line per configuration and, last, one JSON summary. Never asserts timings.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PG_SCRIPT = REPO / "scripts" / "pg_test_server.sh"

CONFIG = """
[defaults]
train_steps = {steps}
checkpoint_every = {every}
learning_starts = 100
buffer_size = 5000
target_update = 250
eval_episodes = 10
final_episodes = 100
seeds = 2

[presets.bench]
"""


def _run(args: list[str], env: dict[str, str]) -> float:
    """Run ``safecli ARGS``; return its wall seconds (raise on failure)."""
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-m", "safecli.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
    )
    seconds = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"safecli {' '.join(args[:3])}… failed:\n{res.stderr[-2000:]}")
    return seconds


def _pg_url(workdir: Path) -> tuple[str, str | None]:
    """A PostgreSQL server URL and, when started here, the folder to destroy afterwards."""
    if os.environ.get("SAFECLI_TEST_PG_URL"):
        return os.environ["SAFECLI_TEST_PG_URL"], None
    out = subprocess.run(
        ["bash", str(PG_SCRIPT), "start"], capture_output=True, text=True, check=True
    ).stdout
    values = dict(line.split("=", 1) for line in out.split() if "=" in line)
    return values["SAFECLI_TEST_PG_URL"], values["PGTEST_DIR"]


def _fresh_pg_database(url: str, name: str) -> str:
    from sqlalchemy import create_engine
    from sqlalchemy.engine import make_url

    admin = make_url(url).set(database="postgres")
    engine = create_engine(admin, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}"')
        conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    engine.dispose()
    return make_url(url).set(database=name).render_as_string(hide_password=False)


def main() -> None:
    """Run every configuration once and print the JSON lines."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=6, help="jobs in the sweep (one per θ)")
    parser.add_argument("--train-steps", type=int, default=1000)
    parser.add_argument("--pg", action="store_true", help="also measure PostgreSQL")
    parser.add_argument("--executors", default="local,local-j2,ray")
    args = parser.parse_args()

    thetas = [f"{0.5 + 0.45 * i / max(1, args.jobs - 1):.3f}" for i in range(args.jobs)]
    results = []
    with tempfile.TemporaryDirectory(prefix="safecli-bench-") as tmp:
        work = Path(tmp)
        cfg = work / "experiments.toml"
        cfg.write_text(CONFIG.format(steps=args.train_steps, every=max(1, args.train_steps // 4)))
        stores = [("sqlite", None)]
        pg_dir = None
        if args.pg:
            pg_base, pg_dir = _pg_url(work)
            stores.append(("postgresql", pg_base))
        try:
            for store, base in stores:
                for name in args.executors.split(","):
                    label = f"{name}-{store}"
                    results_dir = work / label
                    results_dir.mkdir()
                    if base is None:
                        db = f"sqlite:///{results_dir / 'bench.db'}"
                    else:
                        db = _fresh_pg_database(base, f"bench_{name.replace('-', '_')}")
                    extra = {
                        "local": ["-j", "1"],
                        "local-j2": ["-j", "2"],
                        "ray": ["--executor", "ray"],
                    }[name]
                    env = {
                        **os.environ,
                        "SAFECLI_RESULTS": str(results_dir),
                        "RAY_USAGE_STATS_ENABLED": "0",
                    }
                    env.pop("SAFECLI_DB", None)
                    cmd = [
                        "run",
                        "--env",
                        "continuum",
                        "--algo",
                        "joint-dqn",
                        *[a for t in thetas for a in ("--theta", t)],
                        "--preset",
                        "bench",
                        "--config",
                        str(cfg),
                        "--db",
                        db,
                        "-q",
                        *extra,
                    ]
                    seconds = _run(cmd, env)
                    row = {
                        "executor": name,
                        "store": store,
                        "jobs": args.jobs,
                        "seeds_per_job": 2,
                        "train_steps": args.train_steps,
                        "wall_seconds": round(seconds, 2),
                        "jobs_per_hour": round(args.jobs / seconds * 3600, 1),
                    }
                    results.append(row)
                    print(json.dumps(row), flush=True)
        finally:
            if pg_dir:
                subprocess.run(["bash", str(PG_SCRIPT), "destroy", pg_dir], check=False)
    summary = {
        "benchmark": "executor_throughput",
        "cpus": os.cpu_count(),
        "jobs_per_hour": {f"{r['executor']}/{r['store']}": r["jobs_per_hour"] for r in results},
        "results": results,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
