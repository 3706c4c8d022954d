"""One job: the seeds of one (domain, algorithm, θ) trained together, checkpointed,
evaluated and recorded.

Order of writes at a checkpoint: metric rows (upserts) first, then the resumable state
(atomic rename). A kill between the two resumes from the previous state and rewrites
the same rows with the same numbers, so nothing is lost or duplicated.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sqlalchemy.exc import SQLAlchemyError

from safecli.agents.loop import Checkpoint
from safecli.config import STAGED_ALGORITHMS, RunSpec, relevant_algo_settings, train_identity
from safecli.domains import get_domain
from safecli.runner import best as best_checkpoint
from safecli.runner import checkpoints, policies, provenance
from safecli.runner.evaluation import evaluate
from safecli.runner.paths import legacy_file
from safecli.store import runs as store
from safecli.store.dbfile import DatabaseFile
from safecli.store.engine import StoreError, make_engine
from safecli.store.schema import FINAL, ROLLOUT, TRAIN, Metric
from safecli.store.urls import scrub


@dataclass(frozen=True)
class Job:
    spec: RunSpec
    seeds: tuple[int, ...]
    db_url: str
    results_dir: str

    @property
    def label(self) -> str:
        theta = "" if self.spec.theta is None else f" θ={self.spec.theta:g}"
        return f"{self.spec.env}/{self.spec.algo}{theta} seeds {list(self.seeds)}"


@dataclass
class JobOutcome:
    label: str
    trained_seeds: list[int]
    skipped_seeds: list[int]
    error: str | None = None
    seconds: float = 0.0


def run_job(job: Job) -> JobOutcome:
    """Run a job in this process; any error is recorded on its runs and returned.

    A store failure where no run can record it (opening the store, claiming, or recording
    a failure while the database is away) is returned as the job's error, in one line."""
    try:
        return _run_job(job)
    except (StoreError, SQLAlchemyError) as e:
        first = (str(e).strip().splitlines() or [""])[0]
        return JobOutcome(job.label, [], [], scrub(f"{type(e).__name__}: {first}", job.db_url))


def _describe(e: BaseException) -> str:
    """One line for a job's error: the OS's own reason for an OSError (ENOSPC, EACCES)."""
    if isinstance(e, checkpoints.CheckpointWriteError):
        return f"{type(e).__name__}: {e.strerror}"
    if isinstance(e, OSError) and e.errno is not None:
        code = errno.errorcode.get(e.errno, str(e.errno))
        where = f": {e.filename}" if e.filename else ""
        return f"{type(e).__name__}: {os.strerror(e.errno)} ({code}){where}"
    return f"{type(e).__name__}: {e}"


def _run_job(job: Job) -> JobOutcome:
    torch.set_num_threads(1)  # one core per job: parallelism comes from --jobs
    t0 = time.time()
    spec = job.spec
    engine = make_engine(job.db_url)
    db_file = DatabaseFile.of(engine)
    owner = store.owner_id()
    prov = provenance.collect()
    run_ids = store.register_runs(
        engine,
        config_hash=spec.config_hash,
        seeds=job.seeds,
        env=spec.env,
        algo=spec.algo,
        theta=spec.theta,
        preset=spec.preset,
        config_json=json.dumps(spec.identity(), sort_keys=True),
        total_steps=spec.total_steps,
        provenance=prov,
    )
    done = store.finished_seeds(engine, spec.config_hash)
    todo = [s for s in job.seeds if s not in done]
    claimed = set(store.claim_runs(engine, [run_ids[s] for s in todo], owner))
    seeds = [s for s in todo if run_ids[s] in claimed]
    outcome = JobOutcome(job.label, seeds, [s for s in job.seeds if s not in seeds])
    if not seeds:
        engine.dispose()
        return outcome
    ids = [run_ids[s] for s in seeds]
    beat = _Heartbeat(engine, {i: 0 for i in ids}, owner)
    beat.start()
    try:
        _train_and_record(job, engine, seeds, ids, beat, db_file)
        db_file.check()  # never mark finished what went to a vanished file
        store.finish_runs(engine, ids, time.time() - t0, owner)
    except KeyboardInterrupt:
        store.release_runs(engine, ids, owner)
        raise
    except store.ClaimLost:  # the runs are someone else's now: leave them alone
        outcome.error = scrub(store.lost_claim_message(engine, ids), job.db_url)
        outcome.trained_seeds = []
    except Exception as e:  # recorded, reported, and the other jobs go on
        outcome.error = scrub(_describe(e), job.db_url)
        if isinstance(e, StoreError) and "database file" in str(e):
            # Its rows are gone, so its checkpoint would resume a run with a hole in it.
            checkpoints.remove(checkpoint_path(job.results_dir, spec.config_hash, seeds))
        detail = scrub(traceback.format_exc(), job.db_url)
        store.fail_runs(engine, ids, outcome.error + "\n" + detail, owner)
    finally:
        beat.stop()
        engine.dispose()
    outcome.seconds = time.time() - t0
    return outcome


class _Heartbeat(threading.Thread):
    """Keeps the runs' heartbeat fresh while a job works, so others see it is alive, and
    notices when another worker took them over (``lost``; the training loop stops)."""

    def __init__(self, engine, progress: dict[int, int], owner: str):
        super().__init__(daemon=True)
        self.engine, self.progress, self.owner = engine, progress, owner
        self.lost: set[int] = set()
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.wait(store.HEARTBEAT_EVERY_S):
            # A missed beat is harmless; the next one retries.
            with contextlib.suppress(Exception):
                self.lost |= store.heartbeat(self.engine, dict(self.progress), self.owner)

    def beat_now(self) -> None:
        """Beat from the training thread; raise `ClaimLost` once any run is someone else's."""
        self.lost |= store.heartbeat(self.engine, dict(self.progress), self.owner)
        self.check()

    def check(self) -> None:
        if self.lost:
            raise store.ClaimLost(f"runs {sorted(self.lost)} taken over")

    def stop(self) -> None:
        self._stop_event.set()


def checkpoint_path(results_dir: str, config_hash: str, seeds: list[int]) -> Path:
    name = f"{config_hash}-seeds-{'-'.join(map(str, seeds))}.pt"
    return Path(results_dir) / "checkpoints" / name


def stage1_key(spec: RunSpec, seeds: list[int]) -> str:
    """Two-DQN's stage 1 depends on the domain, the training settings and the seeds only."""
    algo = relevant_algo_settings("two-dqn", spec.algo_settings)
    algo.pop("mask_bellman")  # stage-2 settings (the deploy shield's stage 1 is the same)
    algo.pop("mask_rule", None)  # (in the hash only away from its default)
    train = train_identity(spec.train)
    # Stage-2 settings that leave the saved state's shapes alone: stage 1 learns P_safe
    # from safe rewards only, and stage 2 empties the buffer that holds scaled rewards.
    for k in ("reward_scale", "double_q", "deploy_best", "n_step"):
        train.pop(k, None)
    ident = {
        "env": spec.env,
        "train": train,
        "algo": algo,
        "seeds": seeds,
    }
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


def _mask_source(spec: RunSpec, results_dir: str):
    if spec.algo not in ("vi-dqn", "tabular-safety"):
        return None  # tabular-safety uses the exact P_safe only to measure its error
    from safecli.groundtruth import has_ground_truth, load_or_solve

    if not has_ground_truth(spec.env):
        raise ValueError(f"vi-dqn needs a value-iteration model; {spec.env} has none")
    return load_or_solve(spec.env, results_dir)


def _train_and_record(
    job: Job, engine, seeds: list[int], ids: list[int], beat: _Heartbeat, db_file: DatabaseFile
):
    from safecli.agents.registry import TRAINERS

    spec = job.spec
    domain = get_domain(spec.env)

    def new_trainer():
        return TRAINERS[spec.algo](
            domain,
            spec.train,
            spec.algo_settings,
            spec.theta,
            seeds,
            mask_source=_mask_source(spec, job.results_dir),
        )

    trainer = new_trainer()
    ckpt_file = checkpoint_path(job.results_dir, spec.config_hash, seeds)
    stage1_file = Path(job.results_dir) / "stage1" / f"{stage1_key(spec, seeds)}.pt"
    resume_file = ckpt_file
    if not ckpt_file.exists() and (legacy := legacy_file(ckpt_file, job.results_dir)):
        resume_file = legacy  # interrupted under an older safecli's layout: resume from there
    state = checkpoints.load(resume_file)
    resumed = _resume(trainer, state, resume_file)
    if resumed is None:
        trainer = new_trainer()  # a half-loaded trainer is not a fresh one
    staged = spec.algo in STAGED_ALGORITHMS  # Two-DQN's stage 1, shared by every θ
    two_dqn_stage1 = not resumed and staged and stage1_file.exists()
    if two_dqn_stage1 and _start_from_stage1(trainer, stage1_file, engine, ids) is None:
        trainer = new_trainer()
    best = best_checkpoint.tracker(trainer, spec.train.deploy_best)
    if resumed and best is not None and "best" in state:
        best.load_state_dict(state["best"])
    t_start = time.time()
    stage1_steps = trainer.stages()[0].steps if staged else None

    def on_checkpoint(ck: Checkpoint) -> None:
        beat.check()  # taken over by another worker: stop before writing anything
        db_file.check()
        rows = []
        for i, (seed, run_id) in enumerate(zip(seeds, ids, strict=True)):
            rows.append(_row(run_id, ck.step, ROLLOUT, ck.stage, ck.rollout[i], t_start))
            result = evaluate(
                domain,
                lambda obs, st, i=i: ck.policy(i, obs, st),
                spec.train.eval_episodes,
                np.random.SeedSequence([seed, 1, ck.step]),
                gamma=trainer.gamma,
                options=spec.train.options,
            )
            rows.append(_row(run_id, ck.step, TRAIN, ck.stage, result, t_start))
            if best is not None:
                best.observe(i, ck.step, ck.stage, result["return_mean"])
        store.upsert_metrics(engine, rows)
        full_state = {"trainer": ck.state()}
        if best is not None:
            full_state["best"] = best.state_dict()
        checkpoints.save_atomic(ckpt_file, full_state)
        if stage1_steps is not None and ck.step == stage1_steps:
            _save_stage1(stage1_file, full_state, engine, ids)
        for run_id in ids:
            beat.progress[run_id] = ck.step
        beat.beat_now()

    trainer.train(on_checkpoint)
    beat.beat_now()
    db_file.check()

    final_rows = []
    last_stage = trainer.stages()[-1].number
    for i, (seed, run_id) in enumerate(zip(seeds, ids, strict=True)):

        def final_eval(i=i, seed=seed):
            return evaluate(
                domain,
                lambda obs, st: trainer.deployed_policy(i, obs, st),
                spec.train.final_episodes,
                np.random.SeedSequence([seed, 2]),
                gamma=trainer.gamma,
                options=spec.train.options,
            )

        step = trainer.global_step
        final_rows.append(_row(run_id, step, FINAL, last_stage, final_eval(), t_start))
        best_row = best.evaluate(i, final_eval) if best is not None else None
        if best_row is not None:  # the best checkpoint, on the same final episodes
            step, phase = best_row["best_step"], best_checkpoint.FINAL_BEST
            final_rows.append(_row(run_id, step, phase, last_stage, best_row, t_start))
        for name, array in _report_arrays(spec, trainer, i).items():
            store.put_array(engine, run_id, name, array)
        kept = policies.policy_state(trainer, i, spec, run_id, seed)
        if kept is not None:  # the deployed policy outlives the checkpoint (runner.policies)
            policies.save(policies.policy_path(job.results_dir, run_id), kept)
    beat.beat_now()  # still ours: only then drop the state a new owner might resume from
    db_file.check()
    store.upsert_metrics(engine, final_rows)
    checkpoints.remove(ckpt_file)
    if (legacy := legacy_file(ckpt_file, job.results_dir)) is not None:
        checkpoints.remove(legacy)


def _row(run_id: int, step: int, phase: str, stage: int, summary: dict, t_start: float) -> dict:
    row = {k: summary[k] for k in store.METRIC_FIELDS if k in summary}
    row.update(run_id=run_id, step=step, phase=phase, stage=stage)
    row["wall_seconds"] = time.time() - t_start
    return row


# ---- Two-DQN: one stage 1 for every θ ---------------------------------------------------------
def _save_stage1(path: Path, state: dict, engine, ids: list[int]) -> None:
    """Keep the trainer at the end of stage 1 and the stage-1 metric rows of each seed."""
    from sqlalchemy import select
    from sqlalchemy.orm import Session

    with Session(engine) as s:
        metrics = s.execute(
            select(Metric).where(Metric.run_id.in_(ids), Metric.stage == 1).order_by(Metric.id)
        ).scalars()
        per_seed: dict[int, list[dict[str, Any]]] = {i: [] for i in range(len(ids))}
        index = {run_id: k for k, run_id in enumerate(ids)}
        for m in metrics:
            row = {c: getattr(m, c) for c in (*store.METRIC_FIELDS, "step", "phase")}
            per_seed[index[m.run_id]].append(row)
    checkpoints.save_atomic(path, {**state, "stage1_rows": [per_seed[k] for k in range(len(ids))]})


def _resume(trainer, state: dict | None, path: Path, *keys: str) -> bool | None:
    """Load a saved trainer state: True if loaded, False if there was none, None if it did
    not fit (moved aside; the trainer may be half-loaded and must be rebuilt)."""
    if state is None:
        return False
    try:
        missing = [k for k in ("trainer", *keys) if k not in state]
        if missing:
            raise KeyError(missing[0])
        trainer.load_state_dict(state["trainer"])
    except Exception as e:  # noqa: BLE001 - loadable file, unusable content: same remedy
        checkpoints.quarantine(path, f"does not fit this trainer: {type(e).__name__}")
        return None
    return True


def _start_from_stage1(trainer, path: Path, engine, ids: list[int]) -> bool | None:
    """A θ-run of Two-DQN starts at stage 2 from the shared stage 1, with its rows."""
    saved = checkpoints.load(path)
    loaded = _resume(trainer, saved, path, "stage1_rows")
    if not loaded:
        return loaded
    rows = []
    for run_id, seed_rows in zip(ids, saved["stage1_rows"], strict=True):
        rows.extend({**r, "run_id": run_id} for r in seed_rows)
    store.upsert_metrics(engine, rows)
    return True


# ---- arrays the reports need (Figure 5) ------------------------------------------------------
def _report_arrays(spec: RunSpec, trainer, seed_index: int) -> dict[str, np.ndarray]:
    """Continuum World: the learned ``max_a P_safe`` on a 100×100 grid over [0, 10]²."""
    if spec.env != "continuum" or not hasattr(trainer, "p"):
        return {}
    from safecli.domains.continuum import WORLD

    xs = np.linspace(0.0, WORLD, 100)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    obs = (np.stack([gx.ravel(), gy.ravel()], -1) - WORLD / 2) / (WORLD / 2)
    obs_t = torch.from_numpy(obs.astype(np.float32))[None]
    p = trainer.p.values(obs_t, slice(seed_index, seed_index + 1))[0].numpy()
    return {"v_safe_grid_100": p.max(-1).reshape(100, 100).astype(np.float32)}
