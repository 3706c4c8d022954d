"""The Python API: what the CLI does, as functions that return values instead of exit codes.

    import safecli
    runs = safecli.train("continuum", "two-dqn", theta=0.99, seeds=2, preset="quick")
    df = safecli.metrics(db, env="continuum", phase="final")
    policy = safecli.load_policy(runs[0].run_id, db)
    actions, info = policy(observations)          # the deployed (masked) greedy policy

``db`` is a SQLAlchemy URL, a path to a SQLite file, or None (``$SAFECLI_DB``, else
``sqlite:///results/safecli.db``) — the same store the CLI reads and writes, so runs
trained from a notebook appear in ``safecli status`` and reports, and the other way round.
`train` checks its arguments and plans its runs with the very function ``safecli run``
uses (`safecli.runner.plan.plan_training`). Errors are raised (``ValueError`` for bad
arguments, ``KeyError`` for an unknown domain, ``safecli.config.ConfigError``,
``safecli.store.engine.StoreError``), never turned into exit codes.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

if TYPE_CHECKING:
    from safecli.runner.policies import Policy

__all__ = ["RunInfo", "train", "metrics", "load_policy"]


@dataclass(frozen=True)
class RunInfo:
    """One (domain, algorithm, θ, seed) run as the store holds it after `train`."""

    run_id: int
    env: str
    algo: str
    theta: float | None
    seed: int
    preset: str
    config_hash: str
    status: str  # "finished", "failed", or "running"/"pending" if another process has it
    trained: bool  # trained by this call (False: it was already finished or taken)
    error: str | None = None


def _url(db: str | Path | None) -> str:
    """A URL from a URL, a SQLite file path, or None (the CLI's default)."""
    from safecli.store.engine import resolve_url

    if isinstance(db, Path) or (isinstance(db, str) and "://" not in db):
        return f"sqlite:///{Path(db)}"
    return resolve_url(db)


def _names(value: str | Sequence[str], what: str) -> list[str]:
    names = [value] if isinstance(value, str) else list(value)
    out = [n.strip() for v in names for n in v.split(",") if n.strip()]
    if not out:
        raise ValueError(f"no {what} given")
    return out


def _seed_list(seeds: int | Sequence[int] | None) -> tuple[int | None, list[int] | None]:
    """``seeds=3`` means seeds 0, 1, 2; a sequence means exactly those seeds (their
    ranges are checked with the CLI's)."""
    if seeds is None or isinstance(seeds, int):
        return seeds, None
    explicit = sorted({int(s) for s in seeds})
    if not explicit:
        raise ValueError("seeds is an empty sequence")
    return None, explicit


def train(
    env: str | Sequence[str],
    algo: str | Sequence[str],
    *,
    theta: float | Sequence[float] | None = None,
    seeds: int | Sequence[int] | None = None,
    preset: str = "paper",
    db: str | Path | None = None,
    config: str | Path | None = None,
    jobs: int = 1,
    progress: bool = False,
    numerics: str | None = None,
) -> list[RunInfo]:
    """Train and evaluate every env × algo × θ × seed asked for, like ``safecli run``.

    Finished runs are skipped and interrupted ones resume, exactly as on the command line.
    ``theta`` applies to masked algorithms (default: the config's θ list); ``seeds`` is a
    count (seeds 0..N-1) or the seeds themselves (default: the config's count). Returns one
    `RunInfo` per run, in the order of the plan; a failed run has ``status == "failed"``
    and its ``error`` (the call does not raise for it, so the other runs' results survive).
    ``numerics``: ``"fast"`` (default: ``$SAFECLI_NUMERICS``, else fast) or
    ``"reproducible"`` (safecli.core.numerics); it is applied to this process when training
    starts, so ``"reproducible"`` raises if this process has already run a torch GEMM in
    another MKL mode.
    """
    from safecli.runner.executor import plan_jobs, run_local
    from safecli.runner.plan import plan_training
    from safecli.runner.scheduling import seeds_for
    from safecli.store.engine import make_engine

    n_seeds, explicit = _seed_list(seeds)
    from safecli.core import numerics as numerics_modes

    mode = numerics_modes.resolve(numerics)
    plan = plan_training(  # the same checks and expansion as `safecli run`
        envs=_names(env, "env"),
        algos=_names(algo, "algo"),
        thetas=None if theta is None else ([theta] if _is_number(theta) else list(theta)),
        seeds=n_seeds,
        seed_values=explicit,
        jobs=jobs,
        preset=preset,
        db=_url(db),
        config=None if config is None else Path(config),
    )
    for note in plan.notes:
        warnings.warn(f"safecli: {note}", stacklevel=2)
    engine = make_engine(plan.db_url)
    planned = []
    for spec in plan.specs:
        seeds_of = seeds_for(spec, plan.n_seeds, plan.seed_values)
        planned.extend(plan_jobs([spec], seeds_of, plan.db_url, plan.results_dir))
    numerics_modes.apply(mode)
    outcomes = run_local(planned, workers=jobs, engine=engine, show_progress=progress)
    trained = {(o.label, s) for o in outcomes for s in o.trained_seeds}
    try:
        return _run_infos(engine, planned, trained)
    finally:
        engine.dispose()


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float)


def _run_infos(engine, planned, trained: set[tuple[str, int]]) -> list[RunInfo]:
    from safecli.store import runs as store

    out = []
    for job in planned:
        by_seed = store.runs_of(engine, job.spec.config_hash, job.seeds)
        for seed in job.seeds:
            r = by_seed[seed]
            first = (r.error or "").splitlines()[0] if r.error else None
            out.append(
                RunInfo(
                    run_id=r.id,
                    env=r.env,
                    algo=r.algo,
                    theta=r.theta,
                    seed=r.seed,
                    preset=r.preset,
                    config_hash=r.config_hash,
                    status=r.status,
                    trained=(job.label, seed) in trained,
                    error=first,
                )
            )
    return out


# Filters `metrics` accepts: a value, or a list of values (any of them).
METRIC_FILTERS = ("env", "algo", "theta", "seed", "phase", "preset", "status", "config_hash")


def metrics(db: str | Path | None = None, **filters: Any) -> pd.DataFrame:
    """Every metric row (checkpoint evaluations, rollouts, final) with its run's labels.

    Columns: the metric fields (``goal``/``unsafe``/``timeout``/``started_terminal`` are
    episode counts out of ``episodes``; ``return_mean`` is the mean discounted return, …),
    the run's ``env``, ``algo``, ``theta``, ``seed``, ``preset``, ``status``,
    ``config_hash``, and ``config`` (the run's stored settings, a dict). Filters: any of
    ``METRIC_FILTERS`` as keyword, with one value or a list, e.g.
    ``metrics(db, env="subhunt", phase=["train", "final"])``.
    """
    from safecli.store.engine import make_engine
    from safecli.store.queries import metrics_frame, runs_frame

    unknown = sorted(set(filters) - set(METRIC_FILTERS))
    if unknown:
        raise ValueError(f"unknown filter(s) {unknown} (known: {', '.join(METRIC_FILTERS)})")
    engine = make_engine(_url(db), create=False)
    try:
        df = metrics_frame(engine)
        runs = runs_frame(engine, with_config=True)
    finally:
        engine.dispose()
    if df.empty:
        return df.assign(config=pd.Series(dtype=object))
    configs = {r.run_id: json.loads(r.config_json) for r in runs.itertuples()}
    # The shown status (``interrupted`` for dead workers) rather than the stored one.
    df["status"] = df["run_id"].map(dict(zip(runs["run_id"], runs["status"], strict=True)))
    df["config"] = df["run_id"].map(configs)
    for key, value in filters.items():
        values = list(value) if isinstance(value, list | tuple | set) else [value]
        if key == "theta":
            mask = pd.Series(False, index=df.index)
            for v in values:
                mask |= df["theta"].isna() if v is None else (df["theta"] - v).abs() < 1e-12
        else:
            mask = df[key].isin(values)
        df = df[mask]
    return df.reset_index(drop=True)


def load_policy(run_id: int, db: str | Path | None = None) -> Policy:
    """The kept policy of finished run ``run_id``: a `safecli.runner.policies.Policy`.

    ``policy(obs)`` → ``(actions, info)`` is the deployed rule (argmax Q over the safe set
    at the run's θ, with the argmax-P_safe fallback); ``policy.act(obs, theta=…)`` picks
    another θ; ``policy.q_values(obs)`` and, for masked runs, ``policy.p_safe(obs)`` (VI-DQN
    also needs ``state=``, the simulator's state) give the raw values. Raises
    ``FileNotFoundError`` for a run that kept none (unfinished, or tabular-safety).
    """
    from safecli.runner.policies import load_run_policy

    return load_run_policy(int(run_id), _url(db))
