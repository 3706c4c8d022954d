"""Writing to the store: registering, claiming and finishing runs; metric upserts.

Every write is idempotent on a natural key (``(config_hash, seed)`` for runs,
``(run, phase, step)`` for metrics, ``(run, name)`` for arrays), so a resumed, retried or
duplicated job converges to the same rows. Claims use ``SELECT … FOR UPDATE SKIP LOCKED``
on PostgreSQL so several ``safecli run`` processes can share one sweep.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Iterable
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
from sqlalchemy import Engine, select, update
from sqlalchemy.orm import Session

from safecli.core.metrics import METRIC_FIELDS  # the metric columns, named once
from safecli.store.retry import retrying
from safecli.store.schema import (
    FAILED,
    FINISHED,
    PENDING,
    RUNNING,
    Evaluation,
    Metric,
    Run,
    RunArray,
)

# A running run whose heartbeat is older than this is "interrupted" and may be re-claimed.
STALE_AFTER = timedelta(seconds=90)
HEARTBEAT_EVERY_S = 15.0


def utcnow() -> datetime:
    return datetime.now(UTC).replace(tzinfo=None)


def owner_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _insert(engine: Engine):
    if engine.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    elif engine.dialect.name == "sqlite":
        from sqlalchemy.dialects.sqlite import insert
    else:  # pragma: no cover - other back ends are not supported for writing
        raise NotImplementedError(f"no upsert for {engine.dialect.name}")
    return insert


@retrying
def register_runs(
    engine: Engine,
    *,
    config_hash: str,
    seeds: Iterable[int],
    env: str,
    algo: str,
    theta: float | None,
    preset: str,
    config_json: str,
    total_steps: int,
    provenance: dict[str, Any],
    design_seeds: Iterable[int] = (),
) -> dict[int, int]:
    """Make sure a runs row exists for every seed; return ``{seed: run_id}``.
    ``design_seeds``: the seeds the cell's settings were chosen on (kept for reports)."""
    insert = _insert(engine)
    seeds = list(seeds)
    now = utcnow()
    rows = [
        dict(
            config_hash=config_hash,
            seed=seed,
            env=env,
            algo=algo,
            theta=theta,
            preset=preset,
            config_json=config_json,
            status=PENDING,
            step=0,
            total_steps=total_steps,
            created_at=now,
            git_commit=provenance.get("git_commit"),
            git_dirty=provenance.get("git_dirty"),
            versions_json=json.dumps(provenance.get("versions", {}), sort_keys=True),
            host=provenance.get("host"),
            design_seeds_json=json.dumps(sorted(design_seeds)),
        )
        for seed in seeds
    ]
    with Session(engine) as s, s.begin():
        if rows:
            s.execute(
                insert(Run).on_conflict_do_nothing(index_elements=["config_hash", "seed"]), rows
            )
        found = s.execute(
            select(Run.seed, Run.id).where(Run.config_hash == config_hash, Run.seed.in_(seeds))
        ).all()
    return {seed: run_id for seed, run_id in found}


def _owner_is_dead(owner: str | None) -> bool:
    """True when the owner was a process on this host that no longer exists."""
    if not owner or ":" not in owner:
        return False
    host, _, pid = owner.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def is_interrupted(run: Run, now: datetime | None = None) -> bool:
    """A run marked running whose worker is gone (heartbeat stale, or dead local pid)."""
    if run.status != RUNNING:
        return False
    now = now or utcnow()
    stale = run.heartbeat is None or now - run.heartbeat > STALE_AFTER
    return stale or _owner_is_dead(run.owner)


@retrying
def claim_runs(engine: Engine, run_ids: Iterable[int], owner: str | None = None) -> list[int]:
    """Take the unfinished, unowned (or interrupted) runs among ``run_ids``; return them."""
    owner = owner or owner_id()
    run_ids = list(run_ids)
    if not run_ids:
        return []
    now = utcnow()
    with Session(engine) as s, s.begin():
        if engine.dialect.name == "sqlite":
            # Take the write lock before reading, so two claimers cannot both see a run free.
            s.connection().exec_driver_sql("BEGIN IMMEDIATE")
        query = select(Run).where(Run.id.in_(run_ids), Run.status != FINISHED).order_by(Run.id)
        if engine.dialect.name == "postgresql":
            query = query.with_for_update(skip_locked=True)
        claimed = []
        for run in s.execute(query).scalars():
            if run.status == RUNNING and not is_interrupted(run, now) and run.owner != owner:
                continue  # someone alive is on it
            run.status, run.owner, run.heartbeat, run.error = RUNNING, owner, now, None
            run.started_at = run.started_at or now
            claimed.append(run.id)
    return claimed


@retrying
def record_provenance(engine: Engine, run_ids: Iterable[int], provenance: dict[str, Any]) -> None:
    """Record who trains the runs among ``run_ids`` that start from step 0 now (a run
    registered earlier, by another command, keeps no provenance of a process that never
    trained it); runs with progress keep what their first training recorded."""
    values = dict(
        git_commit=provenance.get("git_commit"),
        git_dirty=provenance.get("git_dirty"),
        versions_json=json.dumps(provenance.get("versions", {}), sort_keys=True),
        host=provenance.get("host"),
    )
    with Session(engine) as s, s.begin():
        s.execute(update(Run).where(Run.id.in_(list(run_ids)), Run.step == 0).values(**values))


class ClaimLost(RuntimeError):
    """Another worker took these runs over (this one's heartbeat went stale): stop."""


def _owned(run_ids, owner: str | None):
    cond = [Run.id.in_(list(run_ids))]
    if owner is not None:
        cond += [Run.owner == owner, Run.status == RUNNING]
    return cond


@retrying
def heartbeat(engine: Engine, progress: dict[int, int], owner: str | None = None) -> set[int]:
    """Refresh the heartbeat and progress (env steps done) of ``{run_id: step}``; with
    ``owner``, only of runs it still holds. Returns the runs it no longer holds."""
    now = utcnow()
    lost = set()
    with Session(engine) as s, s.begin():
        for run_id, step in progress.items():
            done = s.execute(
                update(Run).where(*_owned([run_id], owner)).values(heartbeat=now, step=step)
            )
            if done.rowcount == 0 and owner is not None:
                lost.add(run_id)
    return lost


@retrying
def lost_claim_message(engine: Engine, run_ids: Iterable[int]) -> str:
    """Who holds the runs now, in one line (for the job's error)."""
    with Session(engine) as s:
        owners = sorted(
            {
                o or "nobody"
                for o in s.execute(select(Run.owner).where(Run.id.in_(run_ids))).scalars()
            }
        )
    return (
        f"lost the claim on run(s) {sorted(run_ids)} to {', '.join(owners)} (this worker's "
        f"heartbeat was older than {STALE_AFTER.total_seconds():.0f} s); stopped training them"
    )


@retrying
def finish_runs(
    engine: Engine,
    run_ids: Iterable[int],
    wall_seconds: float,
    owner: str | None = None,
    timing: dict[str, float] | None = None,
) -> None:
    """Mark runs finished; with ``owner``, only if it still holds every one of them
    (else `ClaimLost`, and nothing changes). ``timing``: where the job's time went
    (safecli.core.timing), kept for the dry run's estimates."""
    run_ids = list(run_ids)
    now = utcnow()
    with Session(engine) as s, s.begin():
        done = s.execute(
            update(Run)
            .where(*_owned(run_ids, owner))
            .values(
                status=FINISHED,
                finished_at=now,
                heartbeat=now,
                wall_seconds=wall_seconds,
                timing_json=None if timing is None else json.dumps(timing, sort_keys=True),
                error=None,
                step=Run.total_steps,
            )
        )
        if owner is not None and done.rowcount != len(run_ids):
            raise ClaimLost(f"runs {run_ids} are no longer held by {owner}")


@retrying
def fail_runs(engine: Engine, run_ids: Iterable[int], error: str, owner: str | None = None) -> None:
    now = utcnow()
    with Session(engine) as s, s.begin():
        s.execute(
            update(Run)
            .where(*_owned(run_ids, owner), Run.status != FINISHED)
            .values(status=FAILED, finished_at=now, heartbeat=now, error=error[:4000])
        )


@retrying
def release_runs(engine: Engine, run_ids: Iterable[int], owner: str | None = None) -> None:
    """Give runs back (e.g. on Ctrl-C) so the next command resumes them at once."""
    with Session(engine) as s, s.begin():
        s.execute(
            update(Run)
            .where(*_owned(run_ids, owner), Run.status == RUNNING)
            .values(status=PENDING, owner=None)
        )


@retrying
def release_owned(engine: Engine, owners: Iterable[str]) -> int:
    """Give back every running run held by one of ``owners`` (workers that were stopped
    before they could release their own); returns how many."""
    owners = list(owners)
    if not owners:
        return 0
    with Session(engine) as s, s.begin():
        done = s.execute(
            update(Run)
            .where(Run.owner.in_(owners), Run.status == RUNNING)
            .values(status=PENDING, owner=None)
        )
    return done.rowcount


@retrying
def upsert_metrics(engine: Engine, rows: list[dict[str, Any]]) -> None:
    """Insert or overwrite metric points keyed by ``(run_id, phase, step)``."""
    if not rows:
        return
    insert = _insert(engine)
    clean = [{k: _plain(v) for k, v in r.items()} for r in rows]
    stmt = insert(Metric)
    stmt = stmt.on_conflict_do_update(
        index_elements=["run_id", "phase", "step"],
        set_={k: stmt.excluded[k] for k in METRIC_FIELDS},
    )
    with Session(engine) as s, s.begin():
        s.execute(stmt, clean)


@retrying
def get_run(engine: Engine, run_id: int) -> Run | None:
    """Run ``run_id`` detached from its session (None if there is none)."""
    with Session(engine) as s:
        run = s.get(Run, run_id)
        if run is not None:
            s.expunge(run)
    return run


@retrying
def runs_of(engine: Engine, config_hash: str, seeds: Iterable[int]) -> dict[int, Run]:
    """The runs of one configuration, by seed (detached)."""
    with Session(engine) as s:
        rows = s.execute(
            select(Run).where(Run.config_hash == config_hash, Run.seed.in_(list(seeds)))
        ).scalars()
        out = {r.seed: r for r in rows}
        s.expunge_all()
    return out


@retrying
def steps_done(engine: Engine, config_hash: str, seeds: Iterable[int]) -> int:
    """Environment steps done so far by the runs of one configuration (progress bars)."""
    with Session(engine) as s:
        steps = s.execute(
            select(Run.step).where(Run.config_hash == config_hash, Run.seed.in_(list(seeds)))
        ).scalars()
        return sum(steps)


@retrying
def add_evaluation(engine: Engine, row: dict[str, Any]) -> int:
    """Store one re-evaluation of a kept policy; return its id."""
    with Session(engine) as s, s.begin():
        ev = Evaluation(**{k: _plain(v) for k, v in row.items()})
        s.add(ev)
        s.flush()
        return ev.id


@retrying
def find_evaluation(engine: Engine, key: dict[str, Any]) -> dict[str, Any] | None:
    """The first stored evaluation whose columns equal ``key`` (None matches NULL), as a
    dict of its columns; None if there is none."""
    where = [
        getattr(Evaluation, k).is_(None) if v is None else getattr(Evaluation, k) == v
        for k, v in key.items()
    ]
    with Session(engine) as s:
        ev = s.execute(select(Evaluation).where(*where).order_by(Evaluation.id)).scalars().first()
        return None if ev is None else {c.name: getattr(ev, c.name) for c in ev.__table__.columns}


@retrying
def stage_rows(engine: Engine, run_ids: list[int], stage: int) -> list[list[dict[str, Any]]]:
    """Each run's metric rows of one training stage (metric fields, step, phase), in the
    order they were written: what Two-DQN's shared stage 1 hands to every θ-run."""
    per_run: dict[int, list[dict[str, Any]]] = {run_id: [] for run_id in run_ids}
    with Session(engine) as s:
        metrics = s.execute(
            select(Metric)
            .where(Metric.run_id.in_(run_ids), Metric.stage == stage)
            .order_by(Metric.id)
        ).scalars()
        for m in metrics:
            per_run[m.run_id].append({c: getattr(m, c) for c in (*METRIC_FIELDS, "step", "phase")})
    return [per_run[run_id] for run_id in run_ids]


@retrying
def put_array(engine: Engine, run_id: int, name: str, array: np.ndarray) -> None:
    insert = _insert(engine)
    array = np.ascontiguousarray(array)
    values = dict(
        run_id=run_id,
        name=name,
        dtype=str(array.dtype),
        shape_json=json.dumps(list(array.shape)),
        data=array.tobytes(),
    )
    stmt = insert(RunArray).values(**values)
    stmt = stmt.on_conflict_do_update(
        index_elements=["run_id", "name"],
        set_={k: stmt.excluded[k] for k in ("dtype", "shape_json", "data")},
    )
    with Session(engine) as s, s.begin():
        s.execute(stmt)


@retrying
def get_array(engine: Engine, run_id: int, name: str) -> np.ndarray | None:
    with Session(engine) as s:
        row = s.execute(
            select(RunArray).where(RunArray.run_id == run_id, RunArray.name == name)
        ).scalar_one_or_none()
        if row is None:
            return None
        return np.frombuffer(row.data, dtype=row.dtype).reshape(json.loads(row.shape_json))


def _plain(v: Any) -> Any:
    """numpy scalars → Python, NaN → NULL (drivers and JSON disagree about both)."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and v != v:
        return None
    return v


@retrying
def finished_seeds(engine: Engine, config_hash: str) -> set[int]:
    with Session(engine) as s:
        return set(
            s.execute(
                select(Run.seed).where(Run.config_hash == config_hash, Run.status == FINISHED)
            ).scalars()
        )


__all__ = [
    "FAILED",
    "ClaimLost",
    "FINISHED",
    "PENDING",
    "RUNNING",
    "claim_runs",
    "fail_runs",
    "finish_runs",
    "finished_seeds",
    "get_array",
    "heartbeat",
    "is_interrupted",
    "put_array",
    "register_runs",
    "release_owned",
    "release_runs",
    "upsert_metrics",
]
