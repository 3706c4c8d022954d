"""``safecli report``: a table or figure of the paper from the database, a paired sweep,
or the kept policies' safety masks diagnosed."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from safecli import validation
from safecli.cli.common import (
    UsageError,
    echo_json,
    guard,
    load_config,
    open_store,
    resolve_envs,
    stdout_console,
)
from safecli.cli.options import (
    ConfigOption,
    DbOption,
    FigureStyle,
    JsonOption,
    algo_filter,
    complete_report,
    preset_filter,
    seed_filter,
)
from safecli.store.paths import results_dir_for  # x.db → x.results/

# Reports whose printed text is the result itself (stdout); the rest print notes (stderr).
CONTENT_REPORTS = ("table1", "aggregate", "claims", "goals", "vs-paper", "benchmark", "all")

_ReportAlgo = algo_filter(
    "Table 1 and the reports on it (aggregate, claims, goals, index.html): "
    "these algorithm(s) or a group. Default: all, the paper's (with the tabular "
    "check beside it); benchmark or every adds the baselines. paired: the "
    "algorithm(s) to pair (default: every one that reads the knob). mask-rules: "
    "these algorithm(s) (default: every one evaluated)."
)
_ReportPreset = preset_filter(
    "mask-rules: only runs of these preset(s) (default: each preset its own rows)."
)
_ReportSeed = seed_filter("mask-rules: only these seed(s), e.g. 0-4 or 1000-1019.")


class ReportFormat(StrEnum):
    md = "md"
    csv = "csv"
    json = "json"
    tex = "tex"


class Deploy(StrEnum):
    last = "last"
    best = "best"
    rule = "rule"
    best_rule = "best-rule"


def _report_algorithms(names: list[str]) -> list[str]:
    """The algorithms a report shows: names and groups; by default the paper's, with the
    algorithms shown beside Table 1 rather than in it (the tabular Theorem-1 check)."""
    from safecli.algorithms import ALGORITHMS, algorithms_in_group, in_table1

    if not names:
        return [*algorithms_in_group("all"), *(a for a in ALGORITHMS if not in_table1(a))]
    return expand_algorithms(names)


def expand_algorithms(names: list[str]) -> list[str]:
    """Algorithm names and groups (``all``, ``benchmark``, …) as algorithm names."""
    from safecli.algorithms import ALGO_GROUPS, ALGORITHMS, algorithms_in_group

    out: list[str] = []
    for a in names:
        if a in ALGO_GROUPS:
            out += algorithms_in_group(a)
        elif a in ALGORITHMS:
            out.append(a)
        else:
            groups = ", ".join(ALGO_GROUPS)
            raise UsageError(
                f"unknown algorithm {a!r} (known: {', '.join(ALGORITHMS)}; groups: {groups})"
            )
    return out


def _paired_report(db, env, algo, param, baseline, where, deploy, as_json) -> str:
    """`report paired`: a swept knob's values against its baseline value, paired by seed."""
    from safecli.core.layout import BEST, DEPLOY, LAST, PAPER, FinalEvaluation
    from safecli.report.paired_sweep import AmbiguousSweep, NoSweep, paired_report

    envs = validation.names(env, "--env")
    if len(envs) != 1 or param is None or baseline is None:
        raise UsageError("report paired needs --env (one domain), --param and --baseline")
    knobs = {}
    for item in where or []:
        knob, eq, value = item.partition("=")
        if not eq or not knob:
            raise UsageError(f"--where {item!r}: expected KNOB=VALUE")
        knobs[knob] = value
    network = BEST if deploy in (Deploy.best, Deploy.best_rule) else LAST
    rule = DEPLOY if deploy in (Deploy.rule, Deploy.best_rule) else PAPER
    phase = FinalEvaluation(network, rule).phase
    algos = validation.names(algo, "--algo") or None
    engine = open_store(db, create=False)
    try:
        return paired_report(
            engine, envs[0], param, baseline, as_json, phase=phase, where=knobs, algos=algos
        )
    except (AmbiguousSweep, NoSweep) as e:
        raise UsageError(str(e)) from None
    finally:
        engine.dispose()


def _mask_rules_report(
    db, env, algo, preset, seed, episodes, eval_seed, baseline, deploy, as_json
) -> str:
    """`report mask-rules`: the stored re-evaluations under rules × θ, each against the
    paper's rule at the baseline θ on the same seeds and episodes."""
    from safecli.config import check_theta
    from safecli.report.mask_rule_grid import (
        AmbiguousEvaluations,
        NoEvaluations,
        mask_rule_report,
    )
    from safecli.report.select import PAPER_THETA

    envs = validation.names(env, "--env")
    if len(envs) != 1:
        raise UsageError("report mask-rules needs --env (one domain)")
    (env_name,) = resolve_envs(envs)
    if deploy not in (Deploy.last, Deploy.best):
        raise UsageError("report mask-rules: --deploy is last or best (the kept policies)")
    selection = dict(
        algos=expand_algorithms(validation.names(algo, "--algo")) or None,
        presets=validation.names(preset, "--preset") or None,
        seeds=validation.seed_values(seed),
        episodes=validation.episodes(episodes),
        eval_seed=None if eval_seed is None else validation.eval_seed(eval_seed),
    )
    baseline = PAPER_THETA if baseline is None else check_theta(baseline, "--baseline-theta")
    engine = open_store(db, create=False)
    try:
        return mask_rule_report(
            engine,
            env_name,
            baseline_theta=baseline,
            checkpoint=deploy.value,
            as_json=as_json,
            **selection,
        )
    except (NoEvaluations, AmbiguousEvaluations) as e:
        raise UsageError(str(e)) from None
    finally:
        engine.dispose()


def _confirmation_report(db, plan: Path | None, out: Path | None, as_json: bool) -> None:
    """`report confirmation`: a committed plan's checks, decided as the plan says."""
    from safecli.report.confirmation import PlanError, load_plan, write_confirmation
    from safecli.store.paths import reports_dir_for

    if plan is None:
        raise UsageError("report confirmation needs --plan FILE (e.g. reports/paper/plan.toml)")
    try:
        load_plan(plan)  # a bad plan: one line, before the database is opened
        engine = open_store(db, create=False)
        try:
            target = out or reports_dir_for(db)
            text, files = write_confirmation(engine, plan, Path(target))
        finally:
            engine.dispose()
    except PlanError as e:
        raise UsageError(str(e)) from None
    if as_json:
        typer.echo(text, err=True)
        echo_json({"report": "confirmation", "out": str(target), "files": [str(f) for f in files]})
        return
    typer.echo(text)
    for f in files:
        typer.echo(f"safecli: wrote {f}", err=True)


@guard
def report(
    name: Annotated[
        str,
        typer.Argument(
            metavar="NAME",
            help="table1, fig1 … fig7, aggregate, claims, goals, vs-paper, mask, paired, "
            "mask-rules, confirmation, all or benchmark.",
            autocompletion=complete_report,
        ),
    ],
    fmt: Annotated[
        list[ReportFormat] | None,
        typer.Option("--format", help="Table format(s): md, csv, json, tex (default md; printed)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Output folder (default: the database's results folder, e.g. "
            "results/safecli.results/reports). Only an explicit --out may overwrite "
            "files tracked by git.",
            show_default=False,
        ),
    ] = None,
    style: Annotated[
        FigureStyle,
        typer.Option("--style", help="Figure style: screen, or paper (3.3/7 in, 8-9 pt)."),
    ] = FigureStyle.screen,
    deploy: Annotated[
        Deploy,
        typer.Option(
            "--deploy",
            help="table1: the last iterate, the best checkpoint, the last iterate under the "
            "preset's deploy_rule, or the best checkpoint under it (best-rule). mask, "
            "mask-rules: the kept last iterate or best checkpoint.",
        ),
    ] = Deploy.last,
    db: DbOption = None,
    config: ConfigOption = None,
    env: Annotated[
        list[str] | None,
        typer.Option(
            "--env", help="mask: domain(s), comma-separated; paired, mask-rules: one domain."
        ),
    ] = None,
    param: Annotated[
        str | None, typer.Option("--param", help="paired: the swept knob (as sweep --param).")
    ] = None,
    baseline: Annotated[
        str | None, typer.Option("--baseline", help="paired: the knob's reference value.")
    ] = None,
    where: Annotated[
        list[str] | None,
        typer.Option(
            "--where",
            metavar="KNOB=VALUE",
            help="paired: only runs with this knob value, to pick one of two sweeps.",
        ),
    ] = None,
    episodes: Annotated[
        int | None,
        typer.Option(
            "--episodes",
            help="mask: recorded test episodes per seed (default 1000). mask-rules: the "
            "evaluations' episode count (default: the one stored).",
            show_default=False,
        ),
    ] = None,
    pairs: Annotated[
        int, typer.Option("--pairs", help="mask: (state, action) pairs per seed to roll out.")
    ] = 200,
    rollouts: Annotated[
        int, typer.Option("--rollouts", help="mask: Monte-Carlo rollouts per pair.")
    ] = 20,
    algo: _ReportAlgo = None,
    plan: Annotated[
        Path | None,
        typer.Option(
            "--plan",
            metavar="FILE",
            help="confirmation: the committed plan (e.g. reports/paper/plan.toml) whose "
            "checks are decided on its seeds, under its correction.",
        ),
    ] = None,
    preset: _ReportPreset = None,
    seed: _ReportSeed = None,
    eval_seed: Annotated[
        int | None,
        typer.Option(
            "--eval-seed",
            help="mask-rules: the evaluations' stream (default: the one stored).",
            show_default=False,
        ),
    ] = None,
    baseline_theta: Annotated[
        float | None,
        typer.Option(
            "--baseline-theta",
            help="mask-rules: θ of the paper's absolute rule every row is paired with "
            "(default 0.99).",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOption = False,
) -> None:
    """Render a table or figure of the paper from the database, or (mask) diagnose masks.

    report mask diagnoses the safety masks of the kept policies.

    report mask-rules pairs the rules and θs of safecli evaluate with the paper's rule.

    Examples:
      safecli report table1 --format csv > table1.csv
      safecli report all --style paper       (every table and figure, and index.html)
      safecli report mask --env continuum
      safecli report mask-rules --env urban --baseline-theta 0.99
      safecli report confirmation --plan reports/paper/plan.toml --db sqlite:///reports/paper/paper.db
    """
    from safecli.report import REPORTS
    from safecli.report.output import TrackedFileError, write_report
    from safecli.report.plotting import STYLES
    from safecli.report.plotting import style as figure_style
    from safecli.store.paths import reports_dir_for

    validation.database(db, writes=False)
    if out is not None:
        validation.writable_dir(out, "--out", create_parents=False)
    rules_only = {
        "--preset": preset,
        "--seed": seed,
        "--eval-seed": eval_seed,
        "--baseline-theta": baseline_theta,
    }
    if name != "mask-rules" and any(v is not None for v in rules_only.values()):
        given = ", ".join(k for k, v in rules_only.items() if v is not None)
        raise UsageError(f"{given}: for 'report mask-rules' only")
    if name == "mask-rules":
        if fmt or out is not None:
            raise UsageError(
                "report mask-rules prints its table (Markdown, or --json); "
                "--format and --out do not apply"
            )
        typer.echo(
            _mask_rules_report(
                db, env, algo, preset, seed, episodes, eval_seed, baseline_theta, deploy, as_json
            )
        )
        return
    if name == "mask":
        episodes = 1000 if episodes is None else episodes
        if min(episodes, pairs, rollouts) < 1:
            raise UsageError("--episodes, --pairs and --rollouts must be at least 1")
        envs = resolve_envs(validation.names(env, "--env")) if env else None
        from safecli.diagnostics.cells import mask_report
        from safecli.diagnostics.diagnose import Budget

        if deploy not in (Deploy.last, Deploy.best):
            raise UsageError("report mask: --deploy is last or best (the kept policies)")
        engine = open_store(db, create=False)
        budget = Budget(episodes=episodes, pairs=pairs, rollouts=rollouts)
        target = out or reports_dir_for(db)
        text = mask_report(
            engine, target, results_dir_for(db), envs=envs, budget=budget, checkpoint=deploy.value
        )
        if as_json:
            files = sorted(str(p) for p in Path(target).glob("mask*") if p.is_file())
            echo_json({"report": "mask", "out": str(target), "files": files})
        else:
            typer.echo(text)
        return
    if name == "paired":
        typer.echo(_paired_report(db, env, algo, param, baseline, where, deploy, as_json))
        return
    if name == "confirmation":
        _confirmation_report(db, plan, out, as_json)
        return
    if plan is not None:
        raise UsageError("--plan applies to 'report confirmation' only")
    if env:
        raise UsageError("--env applies to 'report mask', 'paired' and 'mask-rules' only")
    if name not in REPORTS:
        raise UsageError(
            f"unknown report {name!r} (available: {', '.join(REPORTS)}, mask, paired, "
            "mask-rules, confirmation)"
        )
    style = validation.choice(str(style), "--style", STYLES)
    if config is not None:
        load_config(config)  # a bad file: one line now, not a silent fallback later
    shown = _report_algorithms(validation.names(algo, "--algo"))
    engine = open_store(db, create=False)
    formats = [f.value for f in fmt] if fmt else None
    from safecli.report.table1 import showing

    try:
        with figure_style(style), showing(None if name == "benchmark" else shown):
            printed, files = write_report(
                name,
                engine,
                out or reports_dir_for(db),
                formats,
                explicit=out is not None,
                deploy=deploy.value,
                config=config,
            )
    except TrackedFileError as e:
        raise UsageError(str(e)) from None
    target = out or reports_dir_for(db)
    if as_json:  # stdout: the JSON alone; what the report says goes to stderr
        if printed:
            typer.echo(printed, err=True)
        echo_json({"report": name, "out": str(target), "files": [str(f) for f in files]})
        return
    if name == "table1" and formats is None and stdout_console().is_terminal:
        from safecli.report.table1_rich import print_table1

        with showing(shown):
            print_table1(engine, stdout_console(), deploy.value)  # md when piped or asked
    elif printed:
        # A table's text is the output (`--format csv > t.csv`); the lines naming what was
        # written, and a figure's lines, are notes.
        marker = f"\n\n{'table1' if name == 'all' else name}: wrote "
        content, sep, notes = printed.partition(marker)
        if name not in CONTENT_REPORTS:
            content, notes = "", printed
        elif sep:
            notes = marker.strip("\n") + notes
        if content:
            typer.echo(content)
        if notes:
            typer.echo(notes, err=True)
    for f in files:
        if str(f) not in printed:  # each file once: the report's own lines name most
            typer.echo(f"safecli: wrote {f}", err=True)
