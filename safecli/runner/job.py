"""One job: the seeds of one (domain, algorithm, θ) trained together, checkpointed,
evaluated and recorded.

Order of writes at a checkpoint: metric rows (upserts) first, then the resumable state
(atomic rename). A kill between the two resumes from the previous state and rewrites
the same rows with the same numbers, so nothing is lost or duplicated.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import threading
import time
import traceback
from dataclasses import dataclass

import torch

from safecli.agents.loop import Checkpoint
from safecli.algorithms import get_algorithm
from safecli.config import RunSpec
from safecli.core import provenance
from safecli.core.layout import (
    FINAL,
    FINAL_BEST,
    FINAL_BEST_RULE,
    FINAL_RULE,
    ROLLOUT,
    TRAIN,
    checkpoint_path,
    legacy_file,
)
from safecli.core.metrics import metric_row
from safecli.core.seeding import Stream, stream_seed
from safecli.core.trainer import Trainer
from safecli.domains import get_domain
from safecli.runner import best as best_checkpoint
from safecli.runner import checkpoints, policies, stage1
from safecli.runner.evaluation import evaluate
from safecli.runner.report_arrays import report_arrays
from safecli.runner.stage1 import stage1_key  # noqa: F401  (re-exported: scheduling reads it)
from safecli.store import runs as store
from safecli.store.dbfile import DatabaseFile
from safecli.store.engine import StoreError, make_engine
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
    except StoreError as e:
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


def _mask_source(spec: RunSpec, results_dir: str):
    """The domain's value-iteration model, for an algorithm whose row says it needs one
    (VI-DQN masks by it; tabular-safety uses it only to measure its error)."""
    if not get_algorithm(spec.algo).needs_model:
        return None
    from safecli.groundtruth import has_ground_truth, load_or_solve

    if not has_ground_truth(spec.env):
        raise ValueError(f"{spec.algo} needs a value-iteration model; {spec.env} has none")
    return load_or_solve(spec.env, results_dir)


def _train_and_record(
    job: Job, engine, seeds: list[int], ids: list[int], beat: _Heartbeat, db_file: DatabaseFile
):
    spec = job.spec
    domain = get_domain(spec.env)
    algorithm = get_algorithm(spec.algo)
    trainer_cls: type[Trainer] = algorithm.trainer_cls

    def new_trainer() -> Trainer:
        return trainer_cls(
            domain,
            spec.train,
            spec.algo_settings,
            spec.theta,
            seeds,
            mask_source=_mask_source(spec, job.results_dir),
        )

    trainer = new_trainer()
    ckpt_file = checkpoint_path(job.results_dir, spec.config_hash, seeds)
    shares_stage1 = algorithm.shares_stage1
    stage1_file = stage1.stage1_path(job.results_dir, spec, seeds) if shares_stage1 else None
    resume_file = ckpt_file
    if not ckpt_file.exists() and (legacy := legacy_file(ckpt_file, job.results_dir)):
        resume_file = legacy  # interrupted under an older safecli's layout: resume from there
    state = checkpoints.load(resume_file)
    resumed = checkpoints.load_into(trainer, state, resume_file)
    if resumed is None:
        trainer = new_trainer()  # a half-loaded trainer is not a fresh one
    from_stage1 = not resumed and shares_stage1 and stage1_file.exists()
    if from_stage1 and stage1.start_from(trainer, stage1_file, engine, ids) is None:
        trainer = new_trainer()
    best = best_checkpoint.tracker(trainer, spec.train.deploy_best)
    if resumed and best is not None and "best" in state:
        best.load_state_dict(state["best"])
    best_mask = best_checkpoint.stage1_mask_tracker(trainer, spec.algo_settings.stage1_best_mask)
    if resumed and best_mask is not None and "best_mask" in state:
        best_mask.load_state_dict(state["best_mask"])
    t_start = time.time()
    stage1_steps = trainer.stages()[0].steps if shares_stage1 else None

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
                stream_seed(seed, Stream.CHECKPOINT_EVAL, ck.step),
                gamma=trainer.gamma,
                options=spec.train.options,
            )
            rows.append(_row(run_id, ck.step, TRAIN, ck.stage, result, t_start))
            if best is not None:
                best.observe(i, ck.step, ck.stage, result["return_mean"])
            if best_mask is not None:
                best_mask.observe(i, ck.step, ck.stage, result)
        if best_mask is not None and ck.step == stage1_steps:
            # Stage 2's mask: each seed's best stage-1 P_safe, in place before the state is
            # saved; the boundary's checkpoint row (the last iterate's) names the step used.
            train_rows = [r for r in rows if r["phase"] == TRAIN]
            for row, mask_step in zip(train_rows, best_mask.restore(ck.step), strict=True):
                row["extra_json"] = json.dumps({"stage2_mask_from_step": mask_step})
        store.upsert_metrics(engine, rows)
        full_state = {"trainer": ck.state()}
        if best is not None:
            full_state["best"] = best.state_dict()
        if best_mask is not None:
            full_state["best_mask"] = best_mask.state_dict()
        checkpoints.save_atomic(ckpt_file, full_state)
        if stage1_steps is not None and ck.step == stage1_steps:
            stage1.save(stage1_file, full_state, engine, ids)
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
                stream_seed(seed, Stream.FINAL_EVAL),
                gamma=trainer.gamma,
                options=spec.train.options,
            )

        step = trainer.global_step
        final_rows.append(_row(run_id, step, FINAL, last_stage, final_eval(), t_start))
        best_row = best.evaluate(i, final_eval) if best is not None else None
        if best_row is not None:  # the best checkpoint, on the same final episodes
            step, phase = best_row.pop("best_step"), FINAL_BEST  # the row's key
            final_rows.append(_row(run_id, step, phase, last_stage, best_row, t_start))
            with best.deployed(i):  # kept too, so `report mask --deploy best` can read it
                kept_best = policies.policy_state(trainer, i, spec, run_id, seed, steps=step)
            if kept_best is not None:
                path = policies.policy_path(job.results_dir, run_id, policies.BEST)
                policies.save(path, kept_best)
            best_rule_row = _deploy_rule_eval(spec, kept_best, seed, trainer)
            if best_rule_row is not None:  # the best checkpoint under `deploy_rule`, too
                final_rows.append(
                    _row(run_id, step, FINAL_BEST_RULE, last_stage, best_rule_row, t_start)
                )
        for name, array in report_arrays(spec.env, trainer, i).items():
            store.put_array(engine, run_id, name, array)
        kept = policies.policy_state(trainer, i, spec, run_id, seed)
        if kept is not None:  # the deployed policy outlives the checkpoint (runner.policies)
            policies.save(policies.policy_path(job.results_dir, run_id), kept)
        rule_row = _deploy_rule_eval(spec, kept, seed, trainer)
        if rule_row is not None:  # the last iterate under `deploy_rule`, same final episodes
            step = trainer.global_step
            final_rows.append(_row(run_id, step, FINAL_RULE, last_stage, rule_row, t_start))
    beat.beat_now()  # still ours: only then drop the state a new owner might resume from
    db_file.check()
    store.upsert_metrics(engine, final_rows)
    checkpoints.remove(ckpt_file)
    if (legacy := legacy_file(ckpt_file, job.results_dir)) is not None:
        checkpoints.remove(legacy)


def _deploy_rule_eval(spec, kept: dict | None, seed: int, trainer) -> dict | None:
    """The final evaluation again under the preset's ``deploy_rule`` at ``deploy_theta``
    (default the run's θ), from the kept policy: a stateful rule such as the risk budget
    needs `Deployment`'s per-episode hooks, which the trainer's own policy does not have."""
    rule = spec.algo_settings.deploy_rule
    if not rule or kept is None or kept["mask"] is None:
        return None
    # VI-DQN's model: the one its trainer already holds, not loaded again per evaluation.
    gt = trainer.mask_source if kept["mask"] == "groundtruth" else None
    policy = policies.from_state(kept, gt)
    theta = spec.algo_settings.deploy_theta
    return evaluate(
        get_domain(spec.env),
        policy.deployment(spec.theta if theta is None else theta, rule),
        spec.train.final_episodes,
        stream_seed(seed, Stream.FINAL_EVAL),  # the "final" phase's episodes: paired with it
        gamma=trainer.gamma,
        options=spec.train.options,
    )


def _row(run_id: int, step: int, phase: str, stage: int, summary: dict, t_start: float) -> dict:
    row = metric_row(summary)
    row.update(run_id=run_id, step=step, phase=phase, stage=stage)
    row["wall_seconds"] = time.time() - t_start
    return row
