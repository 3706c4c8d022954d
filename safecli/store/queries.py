"""Reading the store into pandas DataFrames for status and reports (bound parameters only)."""

from __future__ import annotations

import json

import pandas as pd
from sqlalchemy import Engine, select

from safecli.core import numerics
from safecli.store.runs import is_interrupted, utcnow
from safecli.store.schema import Evaluation, Metric, Run

RUN_COLUMNS = [
    Run.id.label("run_id"),
    Run.config_hash,
    Run.seed,
    Run.env,
    Run.algo,
    Run.theta,
    Run.preset,
    Run.status,
    Run.step,
    Run.total_steps,
    Run.owner,
    Run.heartbeat,
    Run.started_at,
    Run.finished_at,
    Run.wall_seconds,
    Run.git_commit,
    Run.git_dirty,
    Run.versions_json,
    Run.host,
    Run.error,
]


def runs_frame(engine: Engine, *, with_config: bool = False) -> pd.DataFrame:
    """One row per run, with status ``interrupted`` for running runs whose worker is gone."""
    cols = RUN_COLUMNS + ([Run.config_json] if with_config else [])
    with engine.connect() as conn:
        df = pd.read_sql(select(*cols).order_by(Run.env, Run.algo, Run.theta, Run.seed), conn)
    if df.empty:
        return df
    now = utcnow()

    def shown_status(row) -> str:
        run = Run(status=row.status, heartbeat=_py_dt(row.heartbeat), owner=row.owner)
        return "interrupted" if is_interrupted(run, now) else row.status

    df["status"] = [shown_status(r) for r in df.itertuples()]
    df["numerics"] = [
        numerics.mode_of(json.loads(v)) if isinstance(v, str) else None for v in df["versions_json"]
    ]
    return df


def _py_dt(value):
    if value is None or pd.isna(value):
        return None
    return pd.Timestamp(value).to_pydatetime()


def metrics_frame(
    engine: Engine,
    *,
    phase: str | None = None,
    envs: list[str] | None = None,
    finished_only: bool = False,
) -> pd.DataFrame:
    """Metric points joined with their run's identity (env, algo, θ, seed, status)."""
    query = select(
        Metric.run_id,
        Metric.step,
        Metric.phase,
        Metric.stage,
        Metric.episodes,
        Metric.goal,
        Metric.unsafe,
        Metric.timeout,
        Metric.started_terminal,
        Metric.return_mean,
        Metric.return_std,
        Metric.steps_mean,
        Metric.goal_steps_mean,
        Metric.mask_fallback_rate,
        Metric.mask_removed_mean,
        Metric.wall_seconds,
        Run.env,
        Run.algo,
        Run.theta,
        Run.seed,
        Run.status,
        Run.config_hash,
        Run.preset,
        Run.total_steps,
    ).join(Run, Run.id == Metric.run_id)
    if phase is not None:
        query = query.where(Metric.phase == phase)
    if envs:
        query = query.where(Run.env.in_(envs))
    if finished_only:
        query = query.where(Run.status == "finished")
    query = query.order_by(Run.env, Run.algo, Run.theta, Run.seed, Metric.phase, Metric.step)
    with engine.connect() as conn:
        return pd.read_sql(query, conn)


def job_timings(engine: Engine) -> pd.DataFrame:
    """One row per finished job that recorded where its time went (``runs.timing_json``):
    env, algo, config hash, the seeds it trained, its widths and evaluation sizes (from
    the run's configuration), and the timing fields (safecli.core.timing)."""
    query = select(Run.env, Run.algo, Run.config_hash, Run.config_json, Run.timing_json).where(
        Run.status == "finished", Run.timing_json.is_not(None)
    )
    with engine.connect() as conn:
        rows = conn.execute(query).all()
    jobs: dict[tuple, dict] = {}
    for env, algo, config_hash, config_json, timing_json in rows:
        spent = json.loads(timing_json)
        train = json.loads(config_json).get("train", {})
        key = (config_hash, spent.get("wall_seconds"))  # the runs of one job share it
        jobs[key] = {
            "env": env,
            "algo": algo,
            "config_hash": config_hash,
            "hidden": tuple(train.get("hidden") or ()),
            "batch_size": train.get("batch_size"),
            **spent,
        }
    return pd.DataFrame(list(jobs.values()))


def evaluations_frame(engine: Engine) -> pd.DataFrame:
    """Every re-evaluation of a kept policy (`safecli evaluate`), one row each."""
    with engine.connect() as conn:
        return pd.read_sql(select(Evaluation).order_by(Evaluation.id), conn)


def evaluations_with_runs(engine: Engine, *, envs: list[str] | None = None) -> pd.DataFrame:
    """Every re-evaluation of a kept policy (``evaluation_id``, its θ, rule, network,
    stream and counts) beside its run's identity: env, algo, preset, seed, status,
    config hash and configuration, the run's own θ as ``run_theta``."""
    query = select(
        Evaluation.id.label("evaluation_id"),
        Evaluation.run_id,
        Evaluation.theta,
        Evaluation.mask_rule,
        Evaluation.checkpoint,
        Evaluation.eval_seed,
        Evaluation.episodes,
        Evaluation.goal,
        Evaluation.unsafe,
        Evaluation.timeout,
        Evaluation.started_terminal,
        Evaluation.return_mean,
        Evaluation.mask_fallback_rate,
        Run.env,
        Run.algo,
        Run.preset,
        Run.seed,
        Run.status,
        Run.config_hash,
        Run.config_json,
        Run.theta.label("run_theta"),
    ).join(Run, Run.id == Evaluation.run_id)
    if envs:
        query = query.where(Run.env.in_(envs))
    with engine.connect() as conn:
        return pd.read_sql(query.order_by(Evaluation.id), conn)


def design_seeds_of(engine: Engine) -> dict[int, tuple[int, ...] | None]:
    """Per run id, the seeds its settings were chosen on; None where the run predates the
    record (or the database its column: schema revisions before 0006)."""
    from sqlalchemy import inspect

    with engine.connect() as conn:
        columns = {c["name"] for c in inspect(conn).get_columns("runs")}
        if "design_seeds_json" not in columns:
            ids = conn.execute(select(Run.id)).scalars().all()
            return dict.fromkeys(ids)
        rows = conn.execute(select(Run.id, Run.design_seeds_json)).all()
    return {i: None if v is None else tuple(json.loads(v)) for i, v in rows}
