"""The result store's tables (SQLAlchemy 2 typed declarative models).

A run is one (domain, algorithm, θ, seed) under one configuration; its identity is
``(config_hash, seed)``. Metrics rows are keyed by ``(run, phase, step)`` and written as
upserts, so a resumed or retried job never duplicates a row.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

# The values of `Metric.phase`, named once below the store and the runner.
from safecli.core.layout import (  # noqa: F401
    FINAL,
    FINAL_BEST,
    FINAL_BEST_RULE,
    FINAL_RULE,
    PHASES,
    ROLLOUT,
    TRAIN,
)

# Mirrors the Alembic revision number (safecli/store/migrations/versions/): every schema
# change is a migration that also writes this number into schema_info, so a safecli older
# than the database (which only knows schema_info) refuses it instead of misreading it.
SCHEMA_VERSION = 6

# Run statuses. "interrupted" is not stored: it is a running run whose heartbeat stopped.
PENDING, RUNNING, FINISHED, FAILED = "pending", "running", "finished", "failed"


class Base(DeclarativeBase):
    pass


class SchemaInfo(Base):
    __tablename__ = "schema_info"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(String(256))


class Run(Base):
    __tablename__ = "runs"
    __table_args__ = (UniqueConstraint("config_hash", "seed", name="uq_run_identity"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    config_hash: Mapped[str] = mapped_column(String(32), index=True)
    seed: Mapped[int] = mapped_column(Integer)
    env: Mapped[str] = mapped_column(String(32), index=True)
    algo: Mapped[str] = mapped_column(String(32), index=True)
    theta: Mapped[float | None] = mapped_column(Float, nullable=True)
    preset: Mapped[str] = mapped_column(String(64))
    config_json: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(16), default=PENDING, index=True)
    step: Mapped[int] = mapped_column(Integer, default=0)  # progress, env steps done
    total_steps: Mapped[int] = mapped_column(Integer, default=0)
    owner: Mapped[str | None] = mapped_column(String(128), nullable=True)  # host:pid
    heartbeat: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    wall_seconds: Mapped[float | None] = mapped_column(Float, nullable=True)
    git_commit: Mapped[str | None] = mapped_column(String(64), nullable=True)
    git_dirty: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    versions_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    host: Mapped[str | None] = mapped_column(String(128), nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    # Where the job's time went (safecli.runner.timing), read by the dry run's estimates.
    timing_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    # The seeds the run's settings were chosen on (experiments.toml's design_seeds).
    design_seeds_json: Mapped[str | None] = mapped_column(Text, nullable=True)


class Metric(Base):
    __tablename__ = "metrics"
    __table_args__ = (UniqueConstraint("run_id", "phase", "step", name="uq_metric_point"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    step: Mapped[int] = mapped_column(Integer)  # env steps of training so far (all stages)
    phase: Mapped[str] = mapped_column(String(16))
    stage: Mapped[int] = mapped_column(Integer, default=1)  # Two-DQN: 1 = P_safe, 2 = Q
    episodes: Mapped[int] = mapped_column(Integer)
    goal: Mapped[int] = mapped_column(Integer)
    unsafe: Mapped[int] = mapped_column(Integer)
    timeout: Mapped[int] = mapped_column(Integer)
    started_terminal: Mapped[int] = mapped_column(Integer)
    return_mean: Mapped[float | None] = mapped_column(Float, nullable=True)  # discounted
    return_std: Mapped[float | None] = mapped_column(Float, nullable=True)
    steps_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    goal_steps_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    mask_fallback_rate: Mapped[float | None] = mapped_column(Float, nullable=True)
    mask_removed_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    wall_seconds: Mapped[float] = mapped_column(Float, default=0.0)
    extra_json: Mapped[str | None] = mapped_column(Text, nullable=True)


class RunArray(Base):
    """Small arrays a report needs from a run (e.g. the learned max P_safe grid, Fig. 5)."""

    __tablename__ = "run_arrays"
    __table_args__ = (UniqueConstraint("run_id", "name", name="uq_run_array"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(64))
    dtype: Mapped[str] = mapped_column(String(16))
    shape_json: Mapped[str] = mapped_column(String(128))
    data: Mapped[bytes] = mapped_column(LargeBinary)


class Evaluation(Base):
    """A re-evaluation of a finished run's kept policy (``safecli evaluate``): its own row,
    so the run's original final numbers (phase ``final`` in metrics) are never touched."""

    __tablename__ = "evaluations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    theta: Mapped[float | None] = mapped_column(Float, nullable=True)  # the mask's θ used
    # The mask rule used when it was not the run's own (NULL: the run's own rule).
    mask_rule: Mapped[str | None] = mapped_column(String(16), nullable=True)
    # Which kept network ran: NULL the last iterate (``run-ID.pt``), "best" the best
    # checkpoint of a ``deploy_best`` run (``run-ID-best.pt``).
    checkpoint: Mapped[str | None] = mapped_column(String(8), nullable=True)
    eval_seed: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(DateTime)
    episodes: Mapped[int] = mapped_column(Integer)
    goal: Mapped[int] = mapped_column(Integer)
    unsafe: Mapped[int] = mapped_column(Integer)
    timeout: Mapped[int] = mapped_column(Integer)
    started_terminal: Mapped[int] = mapped_column(Integer)
    return_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    return_std: Mapped[float | None] = mapped_column(Float, nullable=True)
    steps_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    goal_steps_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    mask_fallback_rate: Mapped[float | None] = mapped_column(Float, nullable=True)
    mask_removed_mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    wall_seconds: Mapped[float] = mapped_column(Float, default=0.0)
