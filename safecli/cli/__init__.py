"""The ``safecli`` command line (Typer). Thin: parse, call the library, print.

Every command takes ``--db URL`` (or ``SAFECLI_DB``) and ``--config FILE``. Bad input —
an unknown domain or algorithm, θ outside [0, 1], a malformed experiments.toml, an
unreachable database — prints one line on stderr and exits with code 2, before anything
is written.
"""

from __future__ import annotations

import json
import os
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from safecli import algorithms as algorithm_table
from safecli import numerics, validation
from safecli.cli.options import (
    AddressOption,
    AlgosOption,
    ConfigOption,
    DbOption,
    DryRunOption,
    EnvsOption,
    Executor,
    ExecutorOption,
    FigureStyle,
    JobsOption,
    JsonOption,
    KeptNetwork,
    KeptNetworkOption,
    LogOption,
    NumericsOption,
    PresetOption,
    QuietOption,
    SeedOption,
    SeedsOption,
    SetOption,
    ThetasOption,
    VersionOption,
    complete_algorithm,
    complete_domain,
    complete_report,
)
from safecli.cli.usage import OneLineGroup
from safecli.store.paths import results_dir_for as _results_dir  # x.db → x.results/

app = typer.Typer(
    cls=OneLineGroup,  # Click's usage errors in safecli's one-line form, exit 2
    add_completion=True,  # --install-completion / --show-completion (bash, zsh, fish, pwsh)
    no_args_is_help=True,
    help="Safe RL with learned safety masks: train, evaluate, and report (Zhan et al.).",
    pretty_exceptions_enable=False,
)


@app.callback()
def _main(
    version: VersionOption = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug", help="On a fault, show the Python traceback (also: SAFECLI_DEBUG=1)."
        ),
    ] = False,
) -> None:
    """Safe RL with learned safety masks: train, evaluate, and report (Zhan et al.)."""
    if debug:
        from safecli.cli.faults import DEBUG_ENV

        os.environ[DEBUG_ENV] = "1"


# What `status --json` and `runs list` show of each run (runs list adds its id).
RUN_COLUMNS = (
    "env",
    "algo",
    "theta",
    "seed",
    "preset",
    "config_hash",
    "status",
    "step",
    "total_steps",
    "numerics",
    "error",
)


# Bad input: reported as one line on stderr, exit code 2 (the one shared validation path).
UsageError = validation.BadInput


def fail(message: str, code: int = 2) -> None:
    typer.echo(f"safecli: error: {message}", err=True)
    raise typer.Exit(code)


def _load_config(config: Path | None, overrides: list[str] | None = None):
    from safecli.config import default_config_path, load_experiments

    return load_experiments(config or default_config_path(), overrides)


def _stdout_console():
    """A rich console on stdout as wide as the terminal (or $COLUMNS); piped, wide enough
    that nothing is cut (there is no terminal width to respect)."""
    from rich.console import Console

    console = Console()
    if console.is_terminal or os.environ.get("COLUMNS"):
        return console
    return Console(width=200)


def _echo_json(payload) -> None:
    typer.echo(json.dumps(payload, indent=2, default=float))


def _engine(db: str | None, *, create: bool = True, check: bool = True, existing: bool = False):
    """The store; a command that writes (``create``) is refused a read-only one up front.
    ``existing``: a command about runs already made (evaluate, runs rm, db upgrade) never
    creates a database, so a mistyped path is one line, not a new empty file."""
    from safecli.store.dbfile import require_writable
    from safecli.store.engine import StoreError, make_engine, mask_url, parse_url, resolve_url
    from safecli.store.urls import sqlite_path

    if existing:
        file = sqlite_path(parse_url(resolve_url(db)))
        if file and not Path(file).is_file():
            raise StoreError(f"no database at {mask_url(resolve_url(db))}")
    engine = make_engine(db, create=create, check=check)
    if create and check:
        require_writable(engine, mask_url(resolve_url(db)))
    return engine


def _resolve_envs(names: list[str]) -> list[str]:
    from safecli.runner.plan import resolve_envs

    return resolve_envs(names)


def _resolve_algos(names: list[str], envs: list[str]) -> list[tuple[str, list[str]]]:
    """Each algorithm with the domains it runs on (``all`` skips impossible pairs)."""
    from safecli.runner.plan import resolve_algos

    notes: list[str] = []
    pairs = resolve_algos(names, envs, notes)
    for note in notes:
        typer.echo(f"safecli: note: {note}", err=True)
    return pairs


def _guard(fn):
    """Bad input: one line on stderr, exit code 2. A fault (anything else): one line,
    exit code 1, the traceback only with --debug (safecli.cli.faults)."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from safecli.cli import faults
        from safecli.cli.usage import CLICK_CONTROL
        from safecli.domains.registry import UnknownDomainError
        from safecli.runner.interrupts import exit_code, install_sigterm_handler
        from safecli.store.engine import StoreError, resolve_url

        install_sigterm_handler()  # SIGTERM stops like Ctrl-C: runs released, a message
        try:
            return fn(*args, **kwargs)
        except (validation.BadInput, StoreError, numerics.NumericsError) as e:
            fail(" ".join(str(e).split()))
        except UnknownDomainError as e:
            fail(str(e.args[0]))
        except KeyboardInterrupt as e:
            fail(
                "interrupted; unfinished runs were released — run the same command again "
                "to resume them from their last checkpoint",
                exit_code(e),
            )
        except CLICK_CONTROL:  # typer.Exit and friends: not faults
            raise
        except Exception as e:  # a fault, not bad input (an EOFError is no Ctrl-C either)
            if faults.debugging():
                raise
            fail(faults.fault_message(e, resolve_url(kwargs.get("db"))), 1)

    return wrapper


# ---------------------------------------------------------------------------------------------
# `run` and `sweep-theta` share one option set (safecli.cli.options) and one path: `_train`.

SWEEP_THETAS = [0.95, 0.96, 0.97, 0.98, 0.99]


def _train(
    *,
    env: list[str] | None,
    env_option: str,
    algo: list[str] | None,
    theta: list[str] | None,
    seeds: int | None,
    seed: list[int] | None,
    preset: str,
    jobs: int,
    executor: str,
    address: str | None,
    dry_run: bool,
    quiet: bool,
    as_json: bool,
    sets: list[str] | None,
    log: list[str] | None,
    db: str | None,
    config: Path | None,
    numerics_mode: str | None = None,
    default_algos: list[str] | None = None,
    default_thetas: list[float] | None = None,
) -> None:
    """Check everything (nothing is written before), expand the cells, run, print."""
    from safecli.runner.interrupts import interrupts_deferred
    from safecli.runner.plan import plan_training

    with interrupts_deferred():  # Ctrl-C inside torch's (pybind11) import would abort
        import torch  # noqa: F401
    from safecli.runner.scheduling import run_specs

    mode = numerics.resolve(numerics_mode)
    executor = validation.choice(str(executor), "--executor", [e.value for e in Executor])
    if executor == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:  # before any database or folder is made
            raise UsageError("--executor ray needs the ray package: pip install 'safecli[ray]'")
    trackers = _trackers(log)
    thetas = validation.theta_list(theta, "--theta")
    plan = plan_training(
        envs=env,
        algos=algo,
        thetas=thetas,
        seeds=seeds,
        seed_values=seed,
        jobs=jobs,
        preset=preset,
        db=db,
        config=config,
        sets=sets,
        env_option=env_option,
        default_algos=default_algos,
        default_thetas=default_thetas,
    )
    for note in plan.notes:
        typer.echo(f"safecli: note: {note}", err=True)
    if thetas:
        _note_unmasked_theta(sorted({s.algo for s in plan.specs}))
    if not dry_run:
        numerics.apply(mode)  # this process and the job processes it starts
    result = run_specs(
        plan.specs,
        seeds_override=plan.seed_values,
        n_seeds=plan.n_seeds,
        db=plan.db_url,
        results_dir=plan.results_dir,
        jobs=jobs,
        executor=executor,
        address=address,
        dry_run=dry_run,
        quiet=quiet,  # progress goes to stderr: --json keeps stdout clean anyway
        with_run_ids=as_json,
        log=trackers,
    )
    if as_json:
        _echo_json(result.summary())
    elif result.plan_text is not None:
        typer.echo(result.plan_text)
    raise typer.Exit(result.code)


@app.command()
@_guard
def run(
    env: EnvsOption = None,
    algo: AlgosOption = None,
    theta: ThetasOption = None,
    seeds: SeedsOption = None,
    seed: SeedOption = None,
    preset: PresetOption = "paper",
    jobs: JobsOption = 1,
    executor: ExecutorOption = Executor.local,
    address: AddressOption = None,
    dry_run: DryRunOption = False,
    quiet: QuietOption = False,
    numerics_mode: NumericsOption = None,
    as_json: JsonOption = False,
    sets: SetOption = None,
    log: LogOption = None,
    db: DbOption = None,
    config: ConfigOption = None,
) -> None:
    """Train and evaluate every domain × algorithm × θ × seed asked for; resume or skip
    what the database already holds.

    Examples:
      safecli run --env continuum --algo dqn,two-dqn --preset quick
      safecli run --env all --algo all --dry-run   (the paper's study: the plan and its time)
      safecli run --env subhunt --algo benchmark --seeds 3
    """
    if not env:
        env = _ask_for_all_domains(dry_run or as_json)
    _train(**locals(), env_option="--env")


def _ask_for_all_domains(no_prompt: bool) -> list[str]:
    """No --env: the whole study is hours of training, so never start it unasked."""
    hint = "--env is required: name domain(s), or --env all for the paper's study (hours)"
    if no_prompt or not (sys.stdin.isatty() and sys.stderr.isatty()):
        raise UsageError(hint)
    if typer.confirm("No --env given: run every domain (--env all)?", default=False, err=True):
        return ["all"]
    raise UsageError(hint)


def _report_algorithms(names: list[str]) -> list[str]:
    """The algorithms a report shows: names and groups; by default the paper's, with the
    algorithms shown beside Table 1 rather than in it (the tabular Theorem-1 check)."""
    from safecli.algorithms import ALGO_GROUPS, ALGORITHMS, algorithms_in_group, in_table1

    if not names:
        return [*algorithms_in_group("all"), *(a for a in ALGORITHMS if not in_table1(a))]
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


def _note_unmasked_theta(algos: list[str]) -> None:
    """A θ is a mask threshold: say so when some chosen algorithm has no mask to apply it to."""
    from safecli.algorithms import ALGORITHMS

    unmasked = [a for a in algos if not ALGORITHMS[a].masked]
    if unmasked:
        typer.echo(
            f"safecli: note: --theta applies to masked algorithms only; "
            f"{', '.join(unmasked)} run without one",
            err=True,
        )


def _trackers(names: list[str] | None) -> tuple[str, ...]:
    """``--log`` names, each a known tracker whose package is installed."""
    import importlib.util

    from safecli.tracking import LOGGERS, NEEDS

    chosen = tuple(dict.fromkeys(validation.names(names, "--log")))
    for name in chosen:
        validation.choice(name, "--log", tuple(LOGGERS))
        package = NEEDS.get(name)
        if package and importlib.util.find_spec(package) is None:
            raise UsageError(f"--log {name} needs the {package} package: pip install {package}")
    return chosen


@app.command()
@_guard
def status(db: DbOption = None, as_json: JsonOption = False, config: ConfigOption = None) -> None:
    """Runs in the database by status, with progress; interrupted runs are shown as such."""
    from safecli.store.engine import mask_url, resolve_url
    from safecli.store.queries import runs_frame

    validation.database(db, writes=False)
    engine = _engine(db, create=False)
    df = runs_frame(engine)
    if as_json:
        rows = [] if df.empty else df[list(RUN_COLUMNS)]
        payload = {
            "db": mask_url(resolve_url(db)),
            "runs": [] if df.empty else json.loads(rows.to_json(orient="records")),
        }
        typer.echo(json.dumps(payload, indent=2))
        return
    if df.empty:
        typer.echo(f"no runs in {mask_url(resolve_url(db))}")
        return
    from rich import box
    from rich.table import Table

    df["theta_s"] = df["theta"].map(lambda t: "-" if t != t or t is None else f"{t:g}")
    cells = df.groupby(["env", "algo", "theta_s", "preset"], sort=True)
    # "cfgs" > 1: experiments.toml changed between runs of a cell (reports show the newest);
    # shown only then, so the usual table fits 80 columns.
    many_configs = bool((cells["config_hash"].nunique() > 1).any())
    statuses = ("finished", "running", "interrupted", "failed", "pending")
    short = {"finished": "done", "running": "run", "interrupted": "intr", "failed": "fail",
             "pending": "todo"}  # fmt: skip
    table = Table(
        title=f"runs in {mask_url(resolve_url(db))}",
        caption="seeds per status; intr: interrupted (resumable), todo: pending",
        box=box.SIMPLE_HEAD,
        show_edge=False,
        pad_edge=False,
        padding=(0, 1),
        collapse_padding=True,
    )
    columns = ["env", "algo", "θ", "preset", *(["cfgs"] if many_configs else [])]
    for col in columns:
        table.add_column(col, no_wrap=True)
    for st in statuses:
        table.add_column(short[st], no_wrap=True, justify="right")
    table.add_column("steps", no_wrap=True, justify="right")
    for (env_, algo_, th, preset_), g in cells:
        counts = g["status"].value_counts()
        prog = g["step"].sum() / max(1, g["total_steps"].sum())
        table.add_row(
            env_,
            algo_,
            th,
            preset_,
            *([str(g["config_hash"].nunique())] if many_configs else []),
            *(str(counts.get(st, 0)) for st in statuses),
            f"{100 * prog:.0f} %",
        )
    _stdout_console().print(table)
    # Like "configs" > 1: a cell whose runs were trained in different numerics modes.
    for (env_, algo_, th), g in df.groupby(["env", "algo", "theta_s"], sort=True):
        modes = g["numerics"].fillna("unrecorded").value_counts().sort_index()
        if len(modes) > 1:
            mix = ", ".join(f"{m} ({n} runs)" for m, n in modes.items())
            typer.echo(f"mixed numerics: {env_}/{algo_} θ={th}: {mix}", err=True)
    failed = df[df["status"] == "failed"]
    for r in failed.itertuples():
        first = (r.error or "").splitlines()[0] if r.error else ""
        typer.echo(f"failed: {r.env}/{r.algo} seed {r.seed}: {first}", err=True)


# Reports whose printed text is the result itself (stdout); the rest print notes (stderr).
CONTENT_REPORTS = ("table1", "aggregate", "claims", "goals", "benchmark", "all")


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


def _paired_report(db, env, algo, param, baseline, where, deploy) -> str:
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
    engine = _engine(db, create=False)
    try:
        return paired_report(
            engine, envs[0], param, baseline, phase=phase, where=knobs, algos=algos
        )
    except (AmbiguousSweep, NoSweep) as e:
        raise UsageError(str(e)) from None
    finally:
        engine.dispose()


@app.command()
@_guard
def report(
    name: Annotated[
        str,
        typer.Argument(
            metavar="NAME",
            help="table1, fig1 … fig7, aggregate, claims, goals, mask, paired, all or benchmark.",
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
            "preset's deploy_rule, or the best checkpoint under it (best-rule). mask: the kept "
            "last iterate or best checkpoint.",
        ),
    ] = Deploy.last,
    db: DbOption = None,
    config: ConfigOption = None,
    env: Annotated[
        list[str] | None,
        typer.Option("--env", help="mask: domain(s), comma-separated; paired: one domain."),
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
        int, typer.Option("--episodes", help="mask: recorded test episodes per seed.")
    ] = 1000,
    pairs: Annotated[
        int, typer.Option("--pairs", help="mask: (state, action) pairs per seed to roll out.")
    ] = 200,
    rollouts: Annotated[
        int, typer.Option("--rollouts", help="mask: Monte-Carlo rollouts per pair.")
    ] = 20,
    algo: Annotated[
        list[str] | None,
        typer.Option(
            "--algo",
            metavar="ALGO[,ALGO…]",
            help="Table 1 and the reports on it (aggregate, claims, goals, index.html): "
            "these algorithm(s) or a group. Default: all, the paper's (with the tabular "
            "check beside it); benchmark or every adds the baselines. paired: the "
            "algorithm(s) to pair (default: every one that reads the knob).",
            show_default=False,
            autocompletion=complete_algorithm,
        ),
    ] = None,
    as_json: JsonOption = False,
) -> None:
    """Render a table or figure of the paper from the database, or (mask) diagnose the
    kept policies' safety masks.

    Examples:
      safecli report table1 --format csv > table1.csv
      safecli report all --style paper       (every table and figure, and index.html)
      safecli report mask --env continuum
    """
    from safecli.report import REPORTS
    from safecli.report.output import TrackedFileError, write_report
    from safecli.report.plotting import STYLES
    from safecli.report.plotting import style as figure_style
    from safecli.store.paths import reports_dir_for

    validation.database(db, writes=False)
    if out is not None:
        validation.writable_dir(out, "--out", create_parents=False)
    if name == "mask":
        if min(episodes, pairs, rollouts) < 1:
            raise UsageError("--episodes, --pairs and --rollouts must be at least 1")
        envs = _resolve_envs(validation.names(env, "--env")) if env else None
        from safecli.diagnostics.cells import mask_report
        from safecli.diagnostics.diagnose import Budget

        if deploy not in (Deploy.last, Deploy.best):
            raise UsageError("report mask: --deploy is last or best (the kept policies)")
        engine = _engine(db, create=False)
        budget = Budget(episodes=episodes, pairs=pairs, rollouts=rollouts)
        target = out or reports_dir_for(db)
        text = mask_report(
            engine, target, _results_dir(db), envs=envs, budget=budget, checkpoint=deploy.value
        )
        if as_json:
            files = sorted(str(p) for p in Path(target).glob("mask*") if p.is_file())
            _echo_json({"report": "mask", "out": str(target), "files": files})
        else:
            typer.echo(text)
        return
    if name == "paired":
        typer.echo(_paired_report(db, env, algo, param, baseline, where, deploy))
        return
    if env:
        raise UsageError("--env applies to 'report mask' and 'report paired' only")
    if name not in REPORTS:
        raise UsageError(f"unknown report {name!r} (available: {', '.join(REPORTS)}, mask)")
    style = validation.choice(str(style), "--style", STYLES)
    if config is not None:
        _load_config(config)  # a bad file: one line now, not a silent fallback later
    shown = _report_algorithms(validation.names(algo, "--algo"))
    engine = _engine(db, create=False)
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
        _echo_json({"report": name, "out": str(target), "files": [str(f) for f in files]})
        return
    if name == "table1" and formats is None and _stdout_console().is_terminal:
        from safecli.report.table1_rich import print_table1

        with showing(shown):
            print_table1(engine, _stdout_console(), deploy.value)  # md when piped or asked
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


@app.command()
@_guard
def envs(as_json: JsonOption = False) -> None:
    """The domains: name, gymnasium id, outcome labels, availability."""
    from safecli.domains.registry import DOMAINS, available_domains
    from safecli.groundtruth import has_ground_truth

    avail = set(available_domains())
    rows = [
        {
            "name": s.name,
            "title": s.title,
            "gym_id": s.gym_id,
            "outcomes": list(s.outcomes),
            "gamma": s.gamma,
            "available": s.name in avail,
            "ground_truth": has_ground_truth(s.name),
            "description": s.description,
        }
        for s in DOMAINS.values()
    ]
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    for r in rows:
        mark = "" if r["available"] else "  (not available)"
        typer.echo(f"{r['name']:<11} {r['gym_id']:<32} {'/'.join(r['outcomes'])}{mark}")


@app.command()
@_guard
def algos(as_json: JsonOption = False) -> None:
    """The algorithms, their group, and what each does; then the --algo group names."""
    from safecli.algorithms import ALGO_GROUPS, ALGORITHMS, algorithms_in_group

    rows = [
        {"name": k, "masked": s.masked, "description": s.description} for k, s in ALGORITHMS.items()
    ]
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    for r in rows:
        group = ALGORITHMS[r["name"]].group
        typer.echo(f"{r['name']:<15} {group:<10} {r['description']}")
    typer.echo("\n--algo groups:")
    for group in ALGO_GROUPS:
        typer.echo(f"  {group:<10} {','.join(algorithms_in_group(group))}")


@app.command()
@_guard
def groundtruth(
    env: Annotated[
        str,
        typer.Argument(
            metavar="ENV", help="subhunt, continuum or urban.", autocompletion=complete_domain
        ),
    ],
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Solve a domain's model by value iteration (or load the cached solution) and print
    its summary figures."""
    from safecli.groundtruth import has_ground_truth, load_or_solve

    _resolve_envs([env])
    if not has_ground_truth(env):
        raise UsageError(f"domain {env!r} has no value-iteration model")
    summary = load_or_solve(env, _results_dir(db)).summary()
    if as_json:
        typer.echo(json.dumps(summary, default=float))
        return
    for k, v in summary.items():
        typer.echo(f"{k:<22} {v}")


@app.command("sweep-theta")
@_guard
def sweep_theta(
    env: Annotated[
        str,
        typer.Argument(
            metavar="ENV", help="Domain (the paper: urban).", autocompletion=complete_domain
        ),
    ],
    algo: AlgosOption = None,
    theta: ThetasOption = None,
    seeds: SeedsOption = None,
    seed: SeedOption = None,
    preset: PresetOption = "paper",
    jobs: JobsOption = 1,
    executor: ExecutorOption = Executor.local,
    address: AddressOption = None,
    dry_run: DryRunOption = False,
    quiet: QuietOption = False,
    numerics_mode: NumericsOption = None,
    as_json: JsonOption = False,
    sets: SetOption = None,
    log: LogOption = None,
    db: DbOption = None,
    config: ConfigOption = None,
) -> None:
    """Schedule exactly the runs of the θ sweep (Figure 7), skipping finished ones; the
    options are run's, with the sweep's algorithms and θs as defaults.

    Two-DQN trains its θ-independent stage 1 once per seed and reuses it for every θ.

    Example:
      safecli sweep-theta urban --seeds 5 --jobs 2
    """
    _train(
        **{**locals(), "env": [env]},
        env_option="ENV",
        default_algos=list(algorithm_table.theta_sweep_algorithms()),
        default_thetas=SWEEP_THETAS,
    )


@app.command("sweep")
@_guard
def sweep(
    env: Annotated[
        str, typer.Argument(metavar="ENV", help="Domain.", autocompletion=complete_domain)
    ],
    param: Annotated[
        str, typer.Option("--param", help="Knob: theta, a training setting or an algorithm knob.")
    ],
    values: Annotated[list[str], typer.Option("--values", help="Values, comma-separated.")],
    algos_: Annotated[
        list[str] | None, typer.Option("--algos", help="Algorithms (default: all that run on ENV).")
    ] = None,
    seeds: SeedsOption = None,
    seed: SeedOption = None,
    preset: Annotated[str, typer.Option("--preset")] = "paper",
    jobs: Annotated[int, typer.Option("--jobs", "-j")] = 1,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="List the runs; train nothing.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
    numerics_mode: NumericsOption = None,
    db: DbOption = None,
    config: ConfigOption = None,
) -> None:
    """A one-knob sweep (safecli.sweep): every value for each algorithm that reads the knob,
    once for those that do not (the reference); finished runs are skipped. --seed picks
    exact seeds, as for held-out checks of a setting chosen on others.

    Example:
      safecli sweep continuum --param lr --values 3e-4,1e-3 --algos dqn,two-dqn --seeds 3
    """
    from safecli.runner.scheduling import run_specs
    from safecli.sweep import parse_values, reads, sweep_specs, value_of

    given = validation.check_training_inputs(
        envs=[env], algos=algos_, thetas_=None, seeds=seeds, seed_list=seed, jobs=jobs, db=db,
        env_option="ENV", algo_option="--algos",
    )  # fmt: skip
    mode = numerics.resolve(numerics_mode)
    parsed = parse_values(param, values)
    exp = _load_config(config)
    pairs = _resolve_algos(given.algos or ["every"], _resolve_envs(given.envs))
    # By default the algorithms that read the knob, and DQN as the reference.
    pairs = [
        (a, e)
        for a, e in pairs
        if e and (given.algos or reads(a, param) or algorithm_table.is_reference(a))
    ]
    specs = sweep_specs(exp, pairs, preset, param, parsed)
    for s in specs:  # the run lines name cells, not values: say which is which
        value = f"{param}={value_of(s, param)}" if reads(s.algo, param) else "reference"
        typer.echo(f"sweep: {s.env}/{s.algo} {value} ({s.config_hash})", err=True)
    results_dir = validation.writable_dir(_results_dir(db), "results folder")
    if not dry_run:
        numerics.apply(mode)
    result = run_specs(
        specs, seeds_override=given.seed_values, n_seeds=given.seeds, db=given.db_url,
        results_dir=results_dir, jobs=jobs, executor="local", address=None,
        dry_run=dry_run, quiet=quiet,
    )  # fmt: skip
    if result.plan_text is not None:  # the plan is the output, as for `run --dry-run`
        typer.echo(result.plan_text)
    raise typer.Exit(result.code)


@app.command("tune")
@_guard
def tune(
    env: Annotated[str, typer.Argument(help="Domain.")],
    algo: Annotated[str, typer.Option("--algo", help="Algorithm to tune (one).")],
    space: Annotated[
        str, typer.Option("--space", help="Search space: shared, masked, or one of --space-file.")
    ] = "shared",
    space_file: Annotated[
        Path | None,
        typer.Option(
            "--space-file", help="TOML file of more spaces (tune.space.NAME).", show_default=False
        ),
    ] = None,
    trials: Annotated[
        int, typer.Option("--trials", help="Trials (the same for every method).")
    ] = 20,
    seeds: Annotated[
        str, typer.Option("--seeds", help="Design seeds, a range or list (0-4, 0,3,7); < 1000.")
    ] = "0-4",
    preset: PresetOption = "paper",
    theta: Annotated[
        float | None, typer.Option("--theta", help="θ of a masked algorithm (one).")
    ] = None,
    objective: Annotated[
        str, typer.Option("--objective", help="safe-return, return or unsafe (docs/TUNING.md).")
    ] = "safe-return",
    max_unsafe: Annotated[
        float, typer.Option("--max-unsafe", help="safe-return: the mean unsafe % allowed.")
    ] = 1.0,
    sampler_seed: Annotated[int, typer.Option("--sampler-seed", help="TPE sampler seed.")] = 0,
    study_db: Annotated[
        str | None,
        typer.Option(
            "--study-db",
            help="Optuna storage URL (default: optuna.db in the store's results folder).",
            show_default=False,
        ),
    ] = None,
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", help="Trials proposed and trained at a time.")
    ] = 1,
    quiet: QuietOption = False,
    as_json: JsonOption = False,
    sets: SetOption = None,
    db: DbOption = None,
    config: ConfigOption = None,
) -> None:
    """Search a space of knobs on design seeds with Optuna; every trial is an ordinary run.
    Prints the best trial as an experiments.toml fragment."""
    from safecli.tune import fragment as frag
    from safecli.tune.objective import OBJECTIVES
    from safecli.tune.search import MAX_TRIALS, TuneRequest, run_tune
    from safecli.tune.seeds import design_seeds
    from safecli.tune.space import load_space
    from safecli.tune.study import require_optuna

    require_optuna()
    for value, what in ((env, "ENV"), (algo, "--algo")):
        if value == "all" or "," in value:
            raise UsageError(f"{what}: tune one cell at a time, got {value!r}")
    design = design_seeds(seeds)
    given = validation.check_training_inputs(
        envs=[env], algos=[algo], thetas_=None if theta is None else [theta], seeds=None,
        seed_list=design, jobs=jobs, db=db, env_option="ENV",
    )  # fmt: skip
    validation.count(trials, "--trials", 1, MAX_TRIALS)
    validation.choice(objective, "--objective", OBJECTIVES)
    if not 0.0 <= max_unsafe <= 100.0:
        raise UsageError(f"--max-unsafe must be a percentage in [0, 100], got {max_unsafe}")
    validation.count(sampler_seed, "--sampler-seed", 0, validation.MAX_SEED_VALUE)
    _resolve_algos(given.algos, _resolve_envs(given.envs))
    exp = _load_config(config, sets)
    req = TuneRequest(
        env=env, algo=algo, space=load_space(space, space_file), trials=trials, seeds=design,
        preset=preset, objective=objective, max_unsafe=max_unsafe,
        theta=given.thetas[0] if given.thetas else None, sampler_seed=sampler_seed,
    )  # fmt: skip
    results_dir = validation.writable_dir(_results_dir(db), "results folder")
    result = run_tune(
        req, exp, db_url=given.db_url, results_dir=results_dir, study_db=study_db, jobs=jobs,
        quiet=quiet or as_json, say=lambda line: typer.echo(line, err=True),
    )  # fmt: skip
    for line in result.failed:  # a fault: one line each, exit 1
        typer.echo(f"safecli: error: {line}; run the same command again to retry it", err=True)
    if as_json:
        _echo_json(frag.as_json(result))
    elif result.best is not None and not result.failed:
        typer.echo(frag.fragment(result), nl=False)
    raise typer.Exit(1 if result.failed else 0)


class ExportFormat(StrEnum):
    csv = "csv"
    parquet = "parquet"
    tensorboard = "tensorboard"


@app.command()
@_guard
def export(
    fmt: Annotated[
        ExportFormat, typer.Option("--format", help="csv, parquet, or tensorboard event files.")
    ] = ExportFormat.csv,
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("export"),
    env: Annotated[
        list[str] | None,
        typer.Option(
            "--env",
            metavar="ENV[,ENV…]",
            help="Only these domain(s).",
            show_default=False,
            autocompletion=complete_domain,
        ),
    ] = None,
    algo: Annotated[
        list[str] | None,
        typer.Option(
            "--algo",
            metavar="ALGO[,ALGO…]",
            help="Only these algorithm(s), or a group (all, benchmark, every).",
            show_default=False,
            autocompletion=complete_algorithm,
        ),
    ] = None,
    preset: Annotated[
        list[str] | None,
        typer.Option("--preset", help="Only these preset(s).", show_default=False),
    ] = None,
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Every metric row with its run's labels (csv/parquet), or TensorBoard event files,
    one directory per run.

    Examples:
      safecli export --format parquet --out exp --env urban --algo all
      safecli export --format tensorboard --out tb && tensorboard --logdir tb
    """
    from safecli.algorithms import ALGO_GROUPS, ALGORITHMS, algorithms_in_group
    from safecli.domains.registry import DOMAINS
    from safecli.export import export as write_export

    envs = validation.names(env, "--env")
    for e in envs:
        if e not in DOMAINS:
            raise UsageError(f"unknown domain {e!r} (known: {', '.join(DOMAINS)})")
    algos: list[str] = []
    for a in validation.names(algo, "--algo"):
        if a not in ALGORITHMS and a not in ALGO_GROUPS:
            raise UsageError(f"unknown algorithm {a!r} (known: {', '.join(ALGORITHMS)})")
        algos += list(algorithms_in_group(a)) if a in ALGO_GROUPS else [a]
    presets = validation.names(preset, "--preset")
    validation.writable_dir(out, "--out", create_parents=False)
    engine = _engine(db, create=False)
    written = write_export(engine, fmt.value, out, env=envs, algo=algos, preset=presets)
    if as_json:
        _echo_json({"format": fmt.value, "out": str(out), "files": [str(p) for p in written]})
        return
    for path in written:
        typer.echo(f"export: wrote {path}")


# ---- kept work: re-evaluate, watch, manage runs, upgrade the schema ----------------------
# Logic lives in safecli.runner.{reevaluate,rerun,policies} and safecli.store.{manage,
# migrations}; these commands only parse, check and print.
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


@app.command()
@_guard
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
    """Re-evaluate a finished run's kept policy; stored as a new evaluation row (the run's
    final numbers are never overwritten).

    Examples:
      safecli evaluate 7 --theta 0.95 --episodes 20000
      safecli evaluate 7 --eval-seed 1 --json     (fresh episodes, machine-readable)
    """
    from safecli.agents.mask_rules import DEPLOY_RULES
    from safecli.runner.reevaluate import PolicyUnavailable, reevaluate

    theta = _finished_policy_checks(run_id, theta, episodes, eval_seed, validation.MAX_EPISODES)
    if mask_rule is not None and mask_rule not in DEPLOY_RULES:
        raise UsageError(f"--mask-rule {mask_rule!r}: expected one of {', '.join(DEPLOY_RULES)}")
    mode = numerics.resolve(numerics_mode)
    engine = _engine(db, existing=True)
    numerics.apply(mode)
    try:
        with numerics.computing():
            row = reevaluate(
                engine,
                run_id,
                _results_dir(db),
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


@app.command()
@_guard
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
    engine = _engine(db, create=False)
    numerics.apply(mode)
    results = _results_dir(db)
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


runs_app = typer.Typer(no_args_is_help=True, help="List, retry and remove individual runs.")
app.add_typer(runs_app, name="runs")


@runs_app.command("list")
@_guard
def runs_list(
    status_: Annotated[
        list[str] | None,
        typer.Option(
            "--status",
            help="Only these statuses (pending, running, interrupted, "
            "finished, failed; comma-separated).",
        ),
    ] = None,
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Every run with its id, cell, seed, status and, for failed runs, the error."""
    from safecli.store.manage import STATUSES, list_runs

    wanted = validation.names(status_, "--status")
    for st in wanted:
        if st not in STATUSES:
            raise UsageError(f"unknown status {st!r} (known: {', '.join(STATUSES)})")
    df = list_runs(_engine(db, create=False), wanted)
    cols = ["run_id", *RUN_COLUMNS]
    rows = [] if df.empty else json.loads(df[cols].to_json(orient="records"))
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    if not rows:
        typer.echo("no runs" + (f" with status {', '.join(wanted)}" if wanted else ""))
        return
    for r in rows:
        th = "-" if r["theta"] is None else f"{r['theta']:g}"
        err = (r["error"] or "").strip().splitlines()
        tail = f"  {err[0][:100]}" if err else ""
        typer.echo(
            f"{r['run_id']:>5} {r['env']:<11} {r['algo']:<14} θ={th:<5} seed {r['seed']:<3} "
            f"{r['preset']:<8} {r['config_hash']} {r['status']:<11} "
            f"{r['step']}/{r['total_steps']}{tail}"
        )


@runs_app.command("retry")
@_guard
def runs_retry(
    run_ids: Annotated[list[int], typer.Argument(help="Run id(s) to run again.")],
    jobs: Annotated[int, typer.Option("--jobs", "-j")] = 1,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
    db: DbOption = None,
) -> None:
    """Run failed or interrupted runs again with the settings they were made with
    (whatever experiments.toml says now); finished runs are left as they are."""
    from safecli.runner.rerun import retry_groups
    from safecli.runner.scheduling import run_specs
    from safecli.store.manage import RunSelectionError, refuse_live, select_runs

    if jobs < 1:
        raise UsageError("--jobs must be >= 1")
    validation.run_ids(run_ids)
    engine = _engine(db, existing=True)
    try:
        df = select_runs(engine, run_ids)
        refuse_live(df, "retry")
        groups = retry_groups(df[df["status"] != "finished"])
    except RunSelectionError as e:
        raise UsageError(str(e)) from None
    engine.dispose()
    skipped = df[df["status"] == "finished"]["run_id"].tolist()
    if skipped:
        typer.echo(
            f"safecli: note: run(s) {', '.join(map(str, skipped))} already finished", err=True
        )
    code = 0
    for spec, seeds in groups:
        code |= run_specs(
            [spec],
            seeds_override=seeds,
            n_seeds=None,
            db=db,
            results_dir=_results_dir(db),
            jobs=jobs,
            executor="local",
            address=None,
            dry_run=False,
            quiet=quiet,
        ).code
    raise typer.Exit(code)


@runs_app.command("rm")
@_guard
def runs_rm(
    run_ids: Annotated[list[int], typer.Argument(help="Run id(s) to remove.")],
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not ask for confirmation.")] = False,
    db: DbOption = None,
) -> None:
    """Remove runs with their metrics, arrays, evaluations, kept policies and checkpoints."""
    from safecli.store.manage import RunSelectionError, refuse_live, remove_runs, select_runs

    validation.run_ids(run_ids)
    engine = _engine(db, existing=True)
    try:
        df = select_runs(engine, run_ids)
        refuse_live(df, "remove")
    except RunSelectionError as e:
        raise UsageError(str(e)) from None
    if not yes and not sys.stdin.isatty():
        raise UsageError("refusing to remove runs without --yes (no terminal to ask on)")
    for r in df.itertuples():
        typer.echo(f"{r.run_id}: {r.env}/{r.algo} seed {r.seed} ({r.status})", err=True)
    if not yes and not typer.confirm(f"remove these {len(df)} run(s) and their files?", err=True):
        raise typer.Exit(1)
    removed = remove_runs(engine, df, _results_dir(db))
    typer.echo(f"removed {len(df)} run(s)")
    for f in removed:
        typer.echo(f"safecli: removed {f}", err=True)


db_app = typer.Typer(no_args_is_help=True, help="The result store's schema.")
app.add_typer(db_app, name="db")


@db_app.command("upgrade")
@_guard
def db_upgrade(db: DbOption = None, as_json: JsonOption = False) -> None:
    """Migrate the database to this safecli's schema (Alembic); a SQLite file is copied to
    <results>/backups/ first."""
    from safecli.store import migrations
    from safecli.store.dbfile import require_writable
    from safecli.store.engine import mask_url, resolve_url

    engine = _engine(db, check=False, existing=True)
    with engine.connect() as conn:
        try:
            st = migrations.status(conn)
        except migrations.SchemaMismatch as e:
            raise UsageError(str(e)) from None
    shown = mask_url(resolve_url(db))
    if st.current is not None and not st.pending:
        if as_json:
            _echo_json({"db": shown, "before": st.current, "after": st.current, "backup": None})
        else:
            typer.echo(f"{shown} is at revision {st.current}, the newest")
        return
    require_writable(engine, shown)  # before the backup: a read-only store gets neither
    if st.current is not None:
        backup = migrations.backup_sqlite(engine, _results_dir(db) / "backups", st.current)
        if backup is not None:
            typer.echo(f"safecli: wrote {backup}", err=True)
    before, after = migrations.upgrade(engine)
    if as_json:
        payload = {"db": shown, "before": before, "after": after}
        _echo_json({**payload, "backup": None if backup is None else str(backup)})
    else:
        typer.echo(f"{shown}: revision {before or '(new)'} → {after}")


config_app = typer.Typer(no_args_is_help=True, help="The experiments file's schema.")
app.add_typer(config_app, name="config")


@config_app.command("schema")
@_guard
def config_schema(
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Write it to this file (default: print it).", show_default=False
        ),
    ] = None,
) -> None:
    """The JSON schema of experiments.toml (every table, key, type, range and default),
    for editors: taplo / VS Code's Even Better TOML read it from a "#:schema" line."""
    from safecli.config import schema_spec
    from safecli.config_schema import json_schema

    text = json.dumps(json_schema(schema_spec()), indent=2, ensure_ascii=False) + "\n"
    if out is None:
        typer.echo(text, nl=False)
        return
    from safecli.report.output import write_text_atomic

    write_text_atomic(validation.writable_file(out, "--out"), text)
    typer.echo(f"safecli: wrote {out}", err=True)


def main() -> None:
    try:
        app()
    except SystemExit:
        raise
    except Exception as e:  # last resort: never a traceback for the user
        from safecli.cli import faults

        if faults.debugging():
            raise
        typer.echo(f"safecli: error: {faults.fault_message(e)}", err=True)
        sys.exit(1)

