"""A finished run's kept policy, played again: evaluate and watch.

The logic lives in safecli.runner.reevaluate (and reevaluate_grid, for several runs, θs
or rules); these commands only parse, check and print.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from safecli import validation
from safecli.cli.common import UsageError, guard, open_store, resolve_envs
from safecli.cli.options import (
    DbOption,
    JsonOption,
    KeptNetwork,
    KeptNetworkOption,
    NumericsOption,
    algo_filter,
    env_filter,
    preset_filter,
    seed_filter,
)
from safecli.core import numerics
from safecli.store.paths import results_dir_for  # x.db → x.results/

if TYPE_CHECKING:
    from safecli.runner.reevaluate_grid import Selection

RunIdArg = Annotated[int, typer.Argument(metavar="RUN_ID", help="Run id (see safecli runs list).")]

_SelectEnv = env_filter("Select the finished runs of these domain(s).")
_SelectAlgo = algo_filter("Select the finished runs of these algorithm(s) or group(s).")
_SelectPreset = preset_filter("Select the finished runs of these preset(s).")
_SelectSeed = seed_filter(
    "Select the finished runs of these seed(s): numbers, lists and ranges, "
    "e.g. 0-4 or 5,6,7 (repeatable)."
)


def _finished_policy_checks(
    run_id: int, theta: float | None, episodes: int | None, eval_seed: int, most: int
) -> float | None:
    """The options of `evaluate` and `watch`, checked before anything is read or played."""
    from safecli.config import check_theta

    validation.run_ids([run_id])
    validation.episodes(episodes, high=most)
    validation.eval_seed(eval_seed)
    return None if theta is None else check_theta(theta, "--theta")


@guard
def evaluate(
    run_ids: Annotated[
        list[int] | None,
        typer.Argument(
            metavar="RUN_ID",
            help="Run id(s) (see safecli runs list); or select runs with --env, --algo, "
            "--preset and --seed.",
            show_default=False,
        ),
    ] = None,
    theta: Annotated[
        list[str] | None,
        typer.Option(
            "--theta",
            metavar="θ[,θ…]",
            help="Mask θ(s), comma-separated or repeated (default: each run's own).",
            show_default=False,
        ),
    ] = None,
    episodes: Annotated[
        int | None, typer.Option("--episodes", help="Episodes (default: the run's final count).")
    ] = None,
    eval_seed: Annotated[
        int, typer.Option("--eval-seed", help="Evaluation stream; 0, 1, … give fresh episodes.")
    ] = 0,
    mask_rule: Annotated[
        list[str] | None,
        typer.Option(
            "--mask-rule",
            metavar="RULE[,RULE…]",
            help="Deploy under these mask rule(s): absolute (the paper's), relative or budget "
            "(a risk budget of 1 − θ per episode); default: the run's own.",
            show_default=False,
        ),
    ] = None,
    env: _SelectEnv = None,
    algo: _SelectAlgo = None,
    preset: _SelectPreset = None,
    seed: _SelectSeed = None,
    deploy: KeptNetworkOption = KeptNetwork.last,
    numerics_mode: NumericsOption = None,
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Re-evaluate finished runs' kept policies; each stored as a new evaluation row.

    The run's final numbers are never overwritten.

    Several runs, θs or rules make a grid: each evaluation already stored is reused.

    A selection names and leaves out runs without a kept policy (or a mask, for θ or rule).

    Compare the rules with: safecli report mask-rules.

    Examples:
      safecli evaluate 7 --theta 0.95 --episodes 20000
      safecli evaluate 7 --eval-seed 1 --json   (fresh episodes, machine-readable)
      safecli evaluate --env urban --mask-rule absolute,budget --theta 0.99,0.999
    """
    from safecli.runner.reevaluate import PolicyUnavailable
    from safecli.runner.reevaluate_grid import evaluate_grid, plan_grid

    grid = _grid_inputs(run_ids, theta, mask_rule, env, algo, preset, seed)
    validation.episodes(episodes, high=validation.MAX_EPISODES)
    validation.eval_seed(eval_seed)
    mode = numerics.resolve(numerics_mode)
    engine = open_store(db, existing=True)
    numerics.apply(mode)  # before a policy is loaded: no matrix product in another mode
    results = results_dir_for(db)
    try:
        plan = plan_grid(engine, results, checkpoint=deploy.value, **grid.plan_args())
    except PolicyUnavailable as e:
        raise UsageError(str(e)) from None
    if plan.skipped:
        typer.echo(f"safecli: note: not evaluated: {_skipped(plan.skipped)}", err=True)
    total = len(plan.points)

    def progress(k, point, row) -> None:
        if grid.single:
            return
        if not as_json:
            typer.echo(_result_line(point.run_id, row, point.mask_rule, deploy))
        what = (
            f"reused evaluation {row['evaluation_id']} (already stored)"
            if row["repeat"]
            else f"stored as evaluation {row['evaluation_id']}"
        )
        typer.echo(f"safecli: [{k}/{total}] run {point.run_id}{_setting(point)}: {what}", err=True)

    try:
        with numerics.computing():
            rows = evaluate_grid(
                engine,
                results,
                plan,
                episodes=episodes,
                eval_seed=eval_seed,
                checkpoint=deploy.value,
                progress=progress,
            )
    except PolicyUnavailable as e:
        raise UsageError(str(e)) from None
    if grid.single:
        _print_single(engine, plan.points[0], rows[0], deploy, as_json)
        return
    if as_json:
        typer.echo(json.dumps(rows, indent=2, default=float))
    reused = sum(bool(r["repeat"]) for r in rows)
    typer.echo(f"safecli: {total} evaluations: {total - reused} stored, {reused} reused", err=True)
    _flag_evaluations(engine, plan.points, rows)


@dataclass(frozen=True)
class _Grid:
    """`evaluate`'s runs, θs and rules, checked; ``single``: the one-run form."""

    run_ids: list[int] | None
    selection: Selection | None
    thetas: list[float] | None
    rules: list[str] | None
    single: bool

    def plan_args(self) -> dict:
        return dict(
            run_ids=self.run_ids, selection=self.selection, thetas=self.thetas, rules=self.rules
        )


def _grid_inputs(run_ids, theta, mask_rule, env, algo, preset, seed) -> _Grid:
    """Every option of `evaluate` that names what to evaluate, checked before the
    database is opened."""
    from safecli.agents.mask_rules import DEPLOY_RULES
    from safecli.cli.reports import expand_algorithms
    from safecli.runner.reevaluate_grid import Selection

    if run_ids:
        validation.run_ids(run_ids)
    thetas = validation.thetas(validation.theta_list(theta, "--theta"), "--theta")
    rules = list(dict.fromkeys(validation.names(mask_rule, "--mask-rule"))) or None
    for rule in rules or []:
        if rule not in DEPLOY_RULES:
            raise UsageError(f"--mask-rule {rule!r}: expected one of {', '.join(DEPLOY_RULES)}")
    envs = validation.names(env, "--env")
    selection = Selection(
        envs=tuple(resolve_envs(envs)) if envs else (),
        algos=tuple(dict.fromkeys(expand_algorithms(validation.names(algo, "--algo")))),
        presets=tuple(validation.names(preset, "--preset")),
        seeds=tuple(validation.seed_values(seed) or ()),
    )
    selecting = selection != Selection()
    if run_ids and selecting:
        raise UsageError("give run ids or a selection (--env, --algo, --preset, --seed), not both")
    if not run_ids and not selecting:
        raise UsageError(
            "give one or more RUN_IDs, or select finished runs with --env, --algo, "
            "--preset or --seed"
        )
    single = bool(run_ids) and len(set(run_ids)) == 1
    single = single and len(thetas or [None]) == 1 and len(rules or [None]) == 1
    return _Grid(
        run_ids=list(run_ids) if run_ids else None,
        selection=selection if selecting else None,
        thetas=thetas,
        rules=rules,
        single=single,
    )


def _skipped(skipped: list[tuple[int, str]]) -> str:
    """``runs 1, 2 (dqn uses no safety mask); run 9 (no kept last policy)``."""
    by_reason: dict[str, list[int]] = {}
    for run_id, why in skipped:
        by_reason.setdefault(why, []).append(run_id)
    return "; ".join(
        f"run{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))} ({why})"
        for why, ids in by_reason.items()
    )


def _setting(point) -> str:
    th = "" if point.theta is None else f" θ={point.theta:g}"
    return th + (f" rule={point.mask_rule}" if point.mask_rule else "")


def _result_line(run_id: int, row: dict, mask_rule: str | None, deploy: KeptNetwork) -> str:
    decided = row["episodes"] - row["started_terminal"]
    unsafe = 100 * row["unsafe"] / decided if decided else float("nan")
    th = "" if row["theta"] is None else f" θ={row['theta']:g}"
    th += f" rule={mask_rule}" if mask_rule else ""
    th += " (best checkpoint)" if deploy == KeptNetwork.best else ""
    return (
        f"run {run_id}{th}: {row['episodes']} episodes, return {row['return_mean']:.3f}, "
        f"goal {row['goal']}, unsafe {row['unsafe']} ({unsafe:.2f} %), timeout {row['timeout']}"
    )


def _print_single(engine, point, row: dict, deploy: KeptNetwork, as_json: bool) -> None:
    """One run at one θ and rule: the row, and whether it was stored or reused."""
    if as_json:
        typer.echo(json.dumps(row, indent=2, default=float))
        _flag_evaluations(engine, [point], [row])
        return
    typer.echo(_result_line(point.run_id, row, point.mask_rule, deploy))
    if row["repeat"]:
        typer.echo(
            f"safecli: a repeat of evaluation {row['evaluation_id']} (the same settings and "
            "episodes): its stored numbers, not stored again; --eval-seed N draws fresh ones",
            err=True,
        )
    else:
        typer.echo(f"safecli: stored as evaluation {row['evaluation_id']}", err=True)
    _flag_evaluations(engine, [point], [row])


def _flag_evaluations(engine, points, rows: list[dict]) -> None:
    """Notes on numbers that are not results: a smoke-test preset, a mask that falls back
    (one line each, however many evaluations)."""
    from safecli.core.result_flags import fallback_note, mask_falls_back, smoke_note
    from safecli.store.runs import get_run

    presets, falling = {}, []
    for point, row in zip(points, rows, strict=True):
        if point.run_id not in presets:
            run = get_run(engine, point.run_id)
            presets[point.run_id] = run.preset if run is not None else None
        rate = row.get("mask_fallback_rate")
        if mask_falls_back(rate):
            where = f"run {point.run_id}" + (_setting(point) if len(rows) > 1 else "")
            falling.append(f"{where} ({100 * rate:.0f} %)")
    notes = list(dict.fromkeys(smoke_note(p) for p in presets.values()))
    notes.append(fallback_note(falling))
    for note in filter(None, notes):
        typer.echo(f"safecli: note: {note}", err=True)


@guard
def watch(
    run_id: RunIdArg,
    gif: Annotated[
        Path | None,
        typer.Option("--gif", help="GIF to write (default <results>/watch/run-ID.gif)."),
    ] = None,
    episodes: Annotated[int, typer.Option("--episodes", help="Episodes to play.")] = 1,
    theta: Annotated[float | None, typer.Option("--theta", help="Mask θ.")] = None,
    eval_seed: Annotated[
        int, typer.Option("--eval-seed", help="Evaluation stream; 0, 1, … give fresh episodes.")
    ] = 0,
    frames: Annotated[
        int, typer.Option("--frames", help="Most frames drawn per episode (every k-th step).")
    ] = 40,
    deploy: KeptNetworkOption = KeptNetwork.last,
    numerics_mode: NumericsOption = None,
    db: DbOption = None,
) -> None:
    """Play episodes of a finished run's kept policy and draw them into a GIF.

    Prints each episode's outcome, steps and return.

    Example:
      safecli watch 7 --episodes 3 --gif run7.gif
    """
    from safecli.runner.reevaluate import PolicyUnavailable
    from safecli.runner.reevaluate import watch as play

    theta = _finished_policy_checks(
        run_id, theta, episodes, eval_seed, validation.MAX_WATCH_EPISODES
    )
    if frames < 1:
        raise UsageError("--frames must be >= 1")
    if gif is not None and gif.suffix.lower() != ".gif":
        raise UsageError(f"--gif {gif}: the file name must end in .gif")
    mode = numerics.resolve(numerics_mode)
    if gif is not None:
        validation.writable_file(gif, "--gif")
    engine = open_store(db, create=False)
    numerics.apply(mode)
    results = results_dir_for(db)
    suffix = "" if deploy == KeptNetwork.last else f"-{deploy.value}"
    target = gif or results / "watch" / f"run-{run_id}{suffix}.gif"
    try:
        with numerics.computing():
            summaries, written = play(
                engine,
                run_id,
                results,
                episodes=episodes,
                eval_seed=eval_seed,
                theta=theta,
                gif=target,
                frames_per_episode=frames,
                checkpoint=deploy.value,
            )
    except PolicyUnavailable as e:
        raise UsageError(str(e)) from None
    for k, e in enumerate(summaries):
        typer.echo(
            f"episode {k}: {e['outcome']} after {e['steps']} steps, return {e['return']:.3f}"
        )
    typer.echo(f"safecli: wrote {written}", err=True)
