"""``safecli evaluate`` over a grid: finished runs × mask rules × θ, each point one
`reevaluate` call, so a point already stored (same run, kept network, rule, θ, episodes
and evaluation stream) is reused rather than played again.

`plan_grid` checks everything before anything is played: runs named by id must exist,
be finished and have kept the network asked for, with a mask wherever a θ or a rule is
given; a selection (domain, algorithm, preset, seeds) keeps its finished runs and lists
the ones it cannot use in `GridPlan.skipped`. `evaluate_grid` then plays the points.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from safecli.core.layout import LAST
from safecli.runner.reevaluate import (
    PolicyUnavailable,
    check_theta_for,
    reevaluate,
    run_policy,
)
from safecli.store.queries import runs_frame
from safecli.store.schema import FINISHED


@dataclass(frozen=True)
class Selection:
    """Which finished runs to evaluate; an empty field selects on nothing."""

    envs: tuple[str, ...] = ()
    algos: tuple[str, ...] = ()
    presets: tuple[str, ...] = ()
    seeds: tuple[int, ...] = ()

    def describe(self) -> str:
        """The selection as the options that made it (for messages)."""
        parts = [("--env", self.envs), ("--algo", self.algos), ("--preset", self.presets)]
        text = [f"{opt} {','.join(v)}" for opt, v in parts if v]
        if self.seeds:
            text.append(f"--seed {','.join(map(str, self.seeds))}")
        return " ".join(text) or "no selection"


@dataclass(frozen=True)
class GridPoint:
    """One evaluation: a run at a θ under a rule (None: the run's own)."""

    run_id: int
    theta: float | None
    mask_rule: str | None


@dataclass
class GridPlan:
    points: list[GridPoint] = field(default_factory=list)
    skipped: list[tuple[int, str]] = field(default_factory=list)  # run id, why


def selected_runs(engine, selection: Selection) -> list[int]:
    """The ids of the finished runs that match ``selection``, oldest first."""
    runs = runs_frame(engine)
    if runs.empty:
        return []
    keep = runs["status"] == FINISHED
    for column, wanted in (
        ("env", selection.envs),
        ("algo", selection.algos),
        ("preset", selection.presets),
        ("seed", selection.seeds),
    ):
        if wanted:
            keep &= runs[column].isin(list(wanted))
    return sorted(int(i) for i in runs.loc[keep, "run_id"])


def plan_grid(
    engine,
    results_dir: Path,
    *,
    run_ids: list[int] | None,
    selection: Selection | None,
    thetas: list[float] | None,
    rules: list[str] | None,
    checkpoint: str = LAST,
) -> GridPlan:
    """The points to evaluate, every run's kept policy loaded and checked first.

    ``thetas``/``rules`` None: each run's own. A run named in ``run_ids`` that cannot be
    evaluated raises `PolicyUnavailable`; a selected one is skipped with a short reason.
    """
    named = run_ids is not None
    ids = list(dict.fromkeys(run_ids)) if named else selected_runs(engine, selection or Selection())
    if not ids:
        raise PolicyUnavailable(f"no finished run matches {(selection or Selection()).describe()}")
    plan = GridPlan()
    for run_id in ids:
        try:
            why = _unusable(engine, results_dir, run_id, thetas, rules, checkpoint, named)
        except PolicyUnavailable as e:
            if len(ids) == 1 or f"run {run_id}" in str(e):
                raise
            raise PolicyUnavailable(f"run {run_id}: {e}") from None
        if why is not None:
            plan.skipped.append((run_id, why))
            continue
        plan.points += [
            GridPoint(run_id, theta, rule) for rule in rules or [None] for theta in thetas or [None]
        ]
    if not plan.points:
        reasons = "; ".join(f"run {i}: {why}" for i, why in plan.skipped)
        raise PolicyUnavailable(f"no selected run can be evaluated ({reasons})")
    return plan


def _unusable(engine, results_dir, run_id, thetas, rules, checkpoint, named) -> str | None:
    """Why the run cannot be evaluated at these points (None: it can). A named run
    raises with the full reason instead, as a single evaluation does."""
    try:
        _, policy = run_policy(engine, run_id, results_dir, checkpoint)
    except PolicyUnavailable:
        if named:
            raise
        return f"no kept {checkpoint} policy"
    if policy.masked or not (thetas or rules):
        return None
    if named:
        check_theta_for(policy, thetas[0] if thetas else None)
        raise PolicyUnavailable(f"--mask-rule: {policy.meta['algo']} uses no safety mask")
    return f"{policy.meta['algo']} uses no safety mask"


Progress = Callable[[int, GridPoint, dict], None]


def evaluate_grid(
    engine,
    results_dir: Path,
    plan: GridPlan,
    *,
    episodes: int | None = None,
    eval_seed: int = 0,
    checkpoint: str = LAST,
    progress: Progress | None = None,
) -> list[dict]:
    """Every point of ``plan`` through `reevaluate` (stored, or the stored row reused);
    ``progress(k, point, row)`` after each, k counting from 1."""
    rows = []
    for k, point in enumerate(plan.points, 1):
        row = reevaluate(
            engine,
            point.run_id,
            results_dir,
            theta=point.theta,
            episodes=episodes,
            eval_seed=eval_seed,
            mask_rule=point.mask_rule,
            checkpoint=checkpoint,
        )
        rows.append(row)
        if progress is not None:
            progress(k, point, row)
    return rows
