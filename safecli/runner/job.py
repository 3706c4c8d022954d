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
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import torch

from safecli.agents.loop import Checkpoint
from safecli.algorithms import get_algorithm
from safecli.config import RunSpec
from safecli.core import numerics, provenance, timing
from safecli.core.layout import (
    BEST,
    DEPLOY,
    LAST,
    PAPER,
    ROLLOUT,
    TRAIN,
    FinalEvaluation,
    checkpoint_path,
    legacy_file,
    policy_path,
)
from safecli.core.metrics import metric_row
from safecli.core.seeding import Stream, stream_seed
from safecli.core.trainer import Trainer
from safecli.domains import get_domain
from safecli.domains.base import DomainSpec
from safecli.runner import best as best_checkpoint
from safecli.runner import checkpoints, policies, stage1
from safecli.runner.evaluation import evaluate
from safecli.runner.report_arrays import report_arrays
from safecli.store import runs as store
from safecli.store.dbfile import DatabaseFile
from safecli.store.engine import Store, StoreError, make_engine
from safecli.store.urls import scrub


@dataclass(frozen=True)
class Job:
    spec: RunSpec
    seeds: tuple[int, ...]
    db_url: str
    results_dir: str
    log: tuple[str, ...] = ()  # live trackers (`safecli.tracking.LOGGERS`), e.g. tensorboard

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
    tally = timing.snapshot()
    if numerics.applied() is None:  # a caller that chose no mode gets the default's
        numerics.apply()
    with numerics.computing():
        return _run_job_in_mode(job, tally)


def _run_job_in_mode(job: Job, tally) -> JobOutcome:
    t0 = time.time()
    engine = make_engine(job.db_url)
    db_file = DatabaseFile.of(engine)
    owner = store.owner_id()
    run_ids = _register(engine, job)
    seeds = _claim(engine, job, run_ids, owner)
    outcome = JobOutcome(job.label, seeds, [s for s in job.seeds if s not in seeds])
    if not seeds:
        engine.dispose()
        return outcome
    ids = [run_ids[s] for s in seeds]
    store.record_provenance(engine, ids, provenance.collect())  # who trains them from step 0
    beat = _Heartbeat(engine, {i: 0 for i in ids}, owner)
    beat.start()
    try:
        trackers = _trackers(job, seeds, ids)
        try:
            _train_and_record(job, engine, seeds, ids, beat, db_file, trackers)
        finally:
            trackers.close()
        db_file.check()  # never mark finished what went to a vanished file
        wall = time.time() - t0
        spent = {"wall_seconds": wall, "seeds": len(ids), **timing.TOTALS.since(tally)}
        store.finish_runs(engine, ids, wall, owner, timing=spent)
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
            checkpoints.remove(checkpoint_path(job.results_dir, job.spec.config_hash, seeds))
        detail = scrub(traceback.format_exc(), job.db_url)
        store.fail_runs(engine, ids, outcome.error + "\n" + detail, owner)
    finally:
        beat.stop()
        engine.dispose()
    outcome.seconds = time.time() - t0
    return outcome


def _register(engine: Store, job: Job) -> dict[int, int]:
    """The job's runs, registered if new: seed → run id."""
    spec = job.spec
    return store.register_runs(
        engine,
        config_hash=spec.config_hash,
        seeds=job.seeds,
        env=spec.env,
        algo=spec.algo,
        theta=spec.theta,
        preset=spec.preset,
        config_json=json.dumps(spec.identity(), sort_keys=True),
        total_steps=spec.total_steps,
        provenance=provenance.collect(),
        design_seeds=spec.design_seeds,
    )


def _claim(engine: Store, job: Job, run_ids: dict[int, int], owner: str) -> list[int]:
    """The seeds this worker trains: not finished yet, and claimed from nobody else."""
    done = store.finished_seeds(engine, job.spec.config_hash)
    todo = [s for s in job.seeds if s not in done]
    claimed = set(store.claim_runs(engine, [run_ids[s] for s in todo], owner))
    return [s for s in todo if run_ids[s] in claimed]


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


def _trackers(job: Job, seeds: list[int], ids: list[int]):
    """The job's live trackers (``run --log``), one labelled stream per run."""
    from safecli.tracking import RunLabels, Trackers

    spec = job.spec
    runs = [
        RunLabels(run_id, spec.env, spec.algo, spec.theta, seed)
        for seed, run_id in zip(seeds, ids, strict=True)
    ]
    trackers = Trackers(job.log, job.results_dir, runs)
    trackers.start({run_id: spec.identity() for run_id in ids})
    return trackers


def _train_and_record(
    job: Job,
    engine: Store,
    seeds: list[int],
    ids: list[int],
    beat: _Heartbeat,
    db_file,
    trackers,
) -> None:
    """Train the claimed seeds (resumed where they stopped), then evaluate and keep what
    each one deploys; its resumable state goes only once every final row is stored."""
    spec = job.spec
    trainer, resumed = _start(job, engine, seeds, ids)
    observers = best_checkpoint.observers(trainer, spec.train, spec.algo_settings)
    for observer in observers:
        if observer.key in resumed:
            observer.load_state_dict(resumed[observer.key])
    runs = _Runs(job, engine, seeds, ids, beat, db_file, get_domain(spec.env), trackers)
    trainer.train(_CheckpointRecorder(runs, trainer, observers))
    runs.still_ours()

    best = best_checkpoint.best_of(observers)
    final_rows = []
    for i, run_id in enumerate(ids):
        final_rows += _final_evaluations(runs, trainer, i, LAST, trainer.global_step)
        if best is not None and best.steps[i] is not None:
            with best.deployed(i):  # kept too, so `report mask --deploy best` can read it
                final_rows += _final_evaluations(runs, trainer, i, BEST, best.steps[i])
        for name, array in report_arrays(spec.env, trainer, i).items():
            store.put_array(engine, run_id, name, array)
    runs.still_ours()  # only then drop the state a new owner might resume from
    store.upsert_metrics(engine, final_rows)
    trackers.log(final_rows)
    ckpt_file = checkpoint_path(job.results_dir, spec.config_hash, seeds)
    checkpoints.remove(ckpt_file)
    if (legacy := legacy_file(ckpt_file, job.results_dir)) is not None:
        checkpoints.remove(legacy)


def _start(job: Job, engine: Store, seeds: list[int], ids: list[int]) -> tuple[Trainer, dict]:
    """The job's trainer: from its own checkpoint if it has one that fits, else from the
    shared stage 1 if there is one, else fresh; and the checkpoint's state ({} if none)."""
    spec = job.spec
    algorithm = get_algorithm(spec.algo)

    def new_trainer() -> Trainer:
        return algorithm.trainer_cls(
            get_domain(spec.env),
            spec.train,
            spec.algo_settings,
            spec.theta,
            seeds,
            mask_source=_mask_source(spec, job.results_dir),
        )

    trainer = new_trainer()
    resume_file = checkpoint_path(job.results_dir, spec.config_hash, seeds)
    if not resume_file.exists() and (legacy := legacy_file(resume_file, job.results_dir)):
        resume_file = legacy  # interrupted under an older safecli's layout: resume from there
    state = checkpoints.load(resume_file)
    numerics.check_resume(state, resume_file)  # a run's numbers come from one mode
    resumed = checkpoints.load_into(trainer, state, resume_file)
    if resumed:
        return trainer, state
    if resumed is None:
        trainer = new_trainer()  # a half-loaded trainer is not a fresh one
    if algorithm.shares_stage1:
        stage1_file = stage1.stage1_path(job.results_dir, spec, seeds)
        if stage1_file.exists() and stage1.start_from(trainer, stage1_file, engine, ids) is None:
            trainer = new_trainer()
    return trainer, {}


@dataclass
class _Runs:
    """The claimed runs of a job while it trains: where their rows go, who holds them."""

    job: Job
    engine: Store
    seeds: list[int]
    ids: list[int]
    beat: _Heartbeat
    db_file: DatabaseFile
    domain: DomainSpec
    trackers: Any  # the live trackers (`safecli.tracking`) the stored rows also go to
    t_start: float = field(default_factory=time.time)

    def still_ours(self) -> None:
        """Raise if another worker took the runs over or the database file went away."""
        self.beat.beat_now()
        self.db_file.check()

    def evaluate(self, trainer, policy, episodes: int, seed: int) -> dict:
        spec = self.job.spec
        return evaluate(
            self.domain, policy, episodes, seed, gamma=trainer.gamma, options=spec.train.options
        )

    def row(self, i: int, step: int, phase: str, stage: int, summary: dict) -> dict:
        return _row(self.ids[i], step, phase, stage, summary, self.t_start)


class _CheckpointRecorder:
    """The training loop's callback: at each checkpoint, each seed's rollout and
    frozen-policy evaluation rows, the observers told, then the rows stored and the
    resumable state saved (in that order: see the module docstring)."""

    def __init__(self, runs: _Runs, trainer: Trainer, observers: list) -> None:
        job = runs.job
        self.runs, self.trainer, self.observers = runs, trainer, observers
        self.file = checkpoint_path(job.results_dir, job.spec.config_hash, runs.seeds)
        shares_stage1 = get_algorithm(job.spec.algo).shares_stage1
        # Two-DQN's stage 1 is saved for every θ at its last checkpoint.
        self.stage1_file = (
            stage1.stage1_path(job.results_dir, job.spec, runs.seeds) if shares_stage1 else None
        )
        self.stage1_steps = trainer.stages()[0].steps if shares_stage1 else None

    def __call__(self, ck: Checkpoint) -> None:
        runs = self.runs
        runs.beat.check()  # taken over by another worker: stop before writing anything
        runs.db_file.check()
        rows, train_rows = [], []
        episodes = runs.job.spec.train.eval_episodes
        for i, seed in enumerate(runs.seeds):
            rows.append(runs.row(i, ck.step, ROLLOUT, ck.stage, ck.rollout[i]))
            policy = partial(ck.policy, i)
            eval_seed = stream_seed(seed, Stream.CHECKPOINT_EVAL, ck.step)
            result = runs.evaluate(self.trainer, policy, episodes, eval_seed)
            train_rows.append(runs.row(i, ck.step, TRAIN, ck.stage, result))
            rows.append(train_rows[-1])
            for observer in self.observers:
                observer.on_evaluation(i, ck.step, ck.stage, result)
        for observer in self.observers:
            observer.on_checkpoint(ck.step, train_rows)
        store.upsert_metrics(runs.engine, rows)
        runs.trackers.log(rows)
        state = {"trainer": ck.state(), **{o.key: o.state_dict() for o in self.observers}}
        state["numerics"] = numerics.applied()  # a resume must run in the same mode
        checkpoints.save_atomic(self.file, state)
        if self.stage1_file is not None and ck.step == self.stage1_steps:
            stage1.save(self.stage1_file, state, runs.engine, runs.ids)
        for run_id in runs.ids:
            runs.beat.progress[run_id] = ck.step
        runs.beat.beat_now()


def _final_evaluations(runs: _Runs, trainer, i: int, network: str, step: int) -> list[dict]:
    """Seed ``i``'s ``network`` (the one the trainer holds now) on the final episodes,
    under the paper's rule and, where the preset sets a ``deploy_rule``, under that one
    too — one row per `FinalEvaluation`, all on the same episodes; kept as a policy file."""
    spec = runs.job.spec
    seed, run_id = runs.seeds[i], runs.ids[i]
    results = {
        FinalEvaluation(network, PAPER): runs.evaluate(
            trainer,
            partial(trainer.deployed_policy, i),
            spec.train.final_episodes,
            stream_seed(seed, Stream.FINAL_EVAL),
        )
    }
    kept = policies.policy_state(trainer, i, spec, run_id, seed, steps=step)
    if kept is not None:  # the deployed policy outlives the checkpoint (runner.policies)
        policies.save(policy_path(runs.job.results_dir, run_id, network), kept)
    ruled = _deploy_rule_eval(spec, kept, seed, trainer)
    if ruled is not None:
        results[FinalEvaluation(network, DEPLOY)] = ruled
    last_stage = trainer.stages()[-1].number
    return [runs.row(i, step, e.phase, last_stage, r) for e, r in results.items()]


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
