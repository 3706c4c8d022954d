"""Eight worker processes hammering one store at once (a SQLite file, then PostgreSQL):
no "database is locked", no run taken twice, no row lost or duplicated.

Each worker opens its own engine on a fresh database (so schema creation races too),
registers every run, then takes runs one at a time as a work queue (`claim_runs`) and, for
each, writes metric points, heartbeats, an array and the finish, while also rewriting a set
of shared rows that every worker upserts (conflicting writes on the same keys).
"""

# ruff: noqa: F811  (the fixtures imported from pg_fixtures are used as arguments)

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time

import numpy as np
import pytest
from sqlalchemy import create_engine, func, select

from safecli.store.schema import Metric, Run, RunArray
from tests.pg_fixtures import REPO, pg_server, pg_url  # noqa: F401

WORKERS = 8
CONFIGS = 4
SEEDS = 4
STEPS = 12  # metric points per run and phase


def _value(run_key: tuple[str, int], phase: str, step: int) -> int:
    """The number every writer of a row writes, so a wrong or torn row would show."""
    h, seed = run_key
    return (int(h[-4:], 16) * 31 + seed * 7 + step * 3 + len(phase)) % 10_007


def worker(url: str, start_at: float, index: int) -> None:
    """One writer process: the body of the load (run with ``python -c``)."""
    from safecli.store import runs as store
    from safecli.store.engine import make_engine

    time.sleep(max(0.0, start_at - time.time()))  # all eight begin together
    engine = make_engine(url)
    keys: dict[int, tuple[str, int]] = {}
    for c in range(CONFIGS):
        h = f"{c:04x}" * 4
        ids = store.register_runs(
            engine,
            config_hash=h,
            seeds=range(SEEDS),
            env="continuum",
            algo="dqn",
            theta=None,
            preset="load",
            config_json="{}",
            total_steps=STEPS,
            provenance={"host": f"worker {index}"},
        )
        keys.update({run_id: (h, seed) for seed, run_id in ids.items()})
    order = sorted(keys)
    random.Random(index).shuffle(order)
    taken = []
    for run_id in order:
        if not store.claim_runs(engine, [run_id]):
            continue
        taken.append(run_id)
        for step in range(1, STEPS + 1):
            rows = [
                dict(
                    run_id=run_id,
                    step=step,
                    phase=phase,
                    stage=1,
                    episodes=5,
                    goal=_value(keys[run_id], phase, step),
                    unsafe=0,
                    timeout=0,
                    started_terminal=0,
                    return_mean=float(step),
                    wall_seconds=0.0,
                )
                for phase in ("rollout", "train")
            ]
            store.upsert_metrics(engine, rows)
            store.heartbeat(engine, {run_id: step})
            # a row every worker rewrites: the same key, the same value, at the same time
            shared = random.Random(index * 1000 + step).choice(sorted(keys))
            store.upsert_metrics(
                engine,
                [
                    dict(
                        run_id=shared,
                        step=0,
                        phase="final",
                        stage=1,
                        episodes=1,
                        goal=_value(keys[shared], "final", 0),
                        unsafe=0,
                        timeout=0,
                        started_terminal=0,
                        wall_seconds=0.0,
                    )
                ],
            )
        store.put_array(engine, run_id, "grid", np.full(3, run_id, np.float32))
        store.finish_runs(engine, [run_id], 1.0)
    engine.dispose()
    print(json.dumps({"taken": taken}))


def _hammer(url: str) -> list[list[int]]:
    start_at = time.time() + 3.0
    code = (
        "import sys; from tests.test_store_load import worker; "
        "worker(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]))"
    )
    env = {**os.environ, "SAFECLI_DB_RETRY_SECONDS": "0"}  # a lock error must surface here
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, url, str(start_at), str(i)],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(WORKERS)
    ]
    results = [p.communicate(timeout=180) for p in procs]
    errors = [err for p, (_, err) in zip(procs, results, strict=True) if p.returncode != 0]
    assert not errors, errors[0]
    assert not any("database is locked" in err for _, err in results)
    return [json.loads(out.strip().splitlines()[-1])["taken"] for out, _ in results]


def _check_store(url: str, taken: list[list[int]]) -> None:
    n_runs = CONFIGS * SEEDS
    flat = [r for t in taken for r in t]
    assert len(flat) == len(set(flat)) == n_runs  # every run taken, and by one worker only
    assert sum(1 for t in taken if t) >= 2  # the work really was shared
    engine = create_engine(url)
    with engine.connect() as conn:
        runs = conn.execute(select(Run.id, Run.config_hash, Run.seed, Run.status)).all()
        counts = conn.execute(
            select(Metric.run_id, Metric.phase, Metric.step, func.count()).group_by(
                Metric.run_id, Metric.phase, Metric.step
            )
        ).all()
        goals = conn.execute(select(Metric.run_id, Metric.phase, Metric.step, Metric.goal)).all()
        arrays = conn.execute(select(func.count()).select_from(RunArray)).scalar()
    engine.dispose()
    assert len(runs) == n_runs and {r.status for r in runs} == {"finished"}
    assert all(n == 1 for *_, n in counts)
    per_run = {(r, p) for r, p, s, _ in counts if p != "final"}
    assert len(per_run) == 2 * n_runs
    assert sum(1 for _, p, _, _ in counts if p != "final") == 2 * n_runs * STEPS
    key = {r.id: (r.config_hash, r.seed) for r in runs}
    assert all(g == _value(key[r], p, s) for r, p, s, g in goals)
    assert arrays == n_runs


def test_eight_writers_on_one_sqlite_file(tmp_path):
    url = f"sqlite:///{tmp_path / 'load.db'}"
    _check_store(url, _hammer(url))


@pytest.mark.postgres
def test_eight_writers_on_postgresql(pg_url):
    _check_store(pg_url, _hammer(pg_url))
