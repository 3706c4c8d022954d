"""A finished run's kept policy, played again: evaluate and watch.

The logic lives in safecli.runner.reevaluate; these commands only parse, check and print.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from safecli import numerics, validation
from safecli.cli.common import UsageError, guard, open_store
from safecli.cli.options import (
    DbOption,
    JsonOption,
    KeptNetwork,
    KeptNetworkOption,
    NumericsOption,
)
from safecli.store.paths import results_dir_for  # x.db → x.results/

RunIdArg = Annotated[int, typer.Argument(metavar="RUN_ID", help="Run id (see safecli runs list).")]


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
    run_id: RunIdArg,
    theta: Annotated[
        float | None, typer.Option("--theta", help="Mask θ (default: the run's own).")
    ] = None,
    episodes: Annotated[
        int | None, typer.Option("--episodes", help="Episodes (default: the run's final count).")
    ] = None,
    eval_seed: Annotated[
        int, typer.Option("--eval-seed", help="Evaluation stream; 0, 1, … give fresh episodes.")
    ] = 0,
    mask_rule: Annotated[
        str | None,
        typer.Option(
            "--mask-rule",
            help="Deploy under this mask rule: absolute (the paper's), relative or budget "
            "(a risk budget of 1 − θ per episode); default: the run's own.",
        ),
    ] = None,
    deploy: KeptNetworkOption = KeptNetwork.last,
    numerics_mode: NumericsOption = None,
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Re-evaluate a finished run's kept policy; stored as a new evaluation row.

    The run's final numbers are never overwritten.

    Examples:
      safecli evaluate 7 --theta 0.95 --episodes 20000
      safecli evaluate 7 --eval-seed 1 --json   (fresh episodes, machine-readable)
    """
    from safecli.agents.mask_rules import DEPLOY_RULES
    from safecli.runner.reevaluate import PolicyUnavailable, reevaluate

    theta = _finished_policy_checks(run_id, theta, episodes, eval_seed, validation.MAX_EPISODES)
    if mask_rule is not None and mask_rule not in DEPLOY_RULES:
        raise UsageError(f"--mask-rule {mask_rule!r}: expected one of {', '.join(DEPLOY_RULES)}")
    mode = numerics.resolve(numerics_mode)
    engine = open_store(db, existing=True)
    numerics.apply(mode)
    try:
        with numerics.computing():
            row = reevaluate(
                engine,
                run_id,
                results_dir_for(db),
                theta=theta,
                episodes=episodes,
                eval_seed=eval_seed,
                mask_rule=mask_rule,
                checkpoint=deploy.value,
            )
    except PolicyUnavailable as e:
        raise UsageError(str(e)) from None
    if as_json:
        typer.echo(json.dumps(row, indent=2, default=float))
        _flag_evaluation(engine, run_id, row)
        return
    decided = row["episodes"] - row["started_terminal"]
    unsafe = 100 * row["unsafe"] / decided if decided else float("nan")
    th = "" if row["theta"] is None else f" θ={row['theta']:g}"
    th += f" rule={mask_rule}" if mask_rule else ""
    th += " (best checkpoint)" if deploy == KeptNetwork.best else ""
    typer.echo(
        f"run {run_id}{th}: {row['episodes']} episodes, return {row['return_mean']:.3f}, "
        f"goal {row['goal']}, unsafe {row['unsafe']} ({unsafe:.2f} %), timeout {row['timeout']}"
    )
    if row["repeat"]:
        typer.echo(
            f"safecli: a repeat of evaluation {row['evaluation_id']} (the same settings and "
            "episodes): its stored numbers, not stored again; --eval-seed N draws fresh ones",
            err=True,
        )
    else:
        typer.echo(f"safecli: stored as evaluation {row['evaluation_id']}", err=True)
    _flag_evaluation(engine, run_id, row)


def _flag_evaluation(engine, run_id: int, row: dict) -> None:
    """Notes on numbers that are not results: a smoke-test preset, a mask that falls back."""
    from safecli.result_flags import fallback_note, mask_falls_back, smoke_note
    from safecli.store.runs import get_run

    run = get_run(engine, run_id)
    notes = [smoke_note(run.preset if run is not None else None)]
    rate = row.get("mask_fallback_rate")
    if mask_falls_back(rate):
        notes.append(fallback_note([f"run {run_id} ({100 * rate:.0f} %)"]))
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
