"""The commands that train: run, sweep-theta, sweep and tune.

`run` and `sweep-theta` share one option set (safecli.cli.options) and one path, `_train`.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from safecli import algorithms as algorithm_table
from safecli import validation
from safecli.cli.common import (
    UsageError,
    echo_json,
    guard,
    load_config,
    resolve_algos,
    resolve_envs,
)
from safecli.cli.options import (
    AddressOption,
    AlgosOption,
    ConfigOption,
    DbOption,
    DryRunOption,
    EnvsOption,
    Executor,
    ExecutorOption,
    JobsOption,
    JsonOption,
    LogOption,
    NumericsOption,
    PresetOption,
    QuietOption,
    SeedOption,
    SeedsOption,
    SetOption,
    ThetasOption,
    complete_algorithm,
    complete_domain,
)
from safecli.core import numerics
from safecli.store.paths import results_dir_for  # x.db → x.results/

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
        echo_json(result.summary())
    elif result.plan_text is not None:
        typer.echo(result.plan_text)
    raise typer.Exit(result.code)


@guard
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
    """Train and evaluate every domain × algorithm × θ × seed chosen.

    Runs the database already holds are resumed, or skipped if finished.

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


@guard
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
    """Schedule exactly the runs of the θ sweep (Figure 7), skipping finished ones.

    The options are run's, with the sweep's algorithms and θs as defaults.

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


@guard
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
    """A one-knob sweep: each value for every algorithm that reads it.

    Algorithms that do not read it run once, as the reference; finished runs are skipped.
    --seed picks exact seeds, as for held-out checks of a setting chosen on others.

    Example:
      safecli sweep continuum --param lr --values 3e-4,1e-3 --algos dqn,two-dqn --seeds 3
    """
    from safecli.config.sweep import parse_values, reads, sweep_specs, value_of
    from safecli.runner.scheduling import run_specs

    given = validation.check_training_inputs(
        envs=[env], algos=algos_, thetas_=None, seeds=seeds, seed_list=seed, jobs=jobs, db=db,
        env_option="ENV", algo_option="--algos",
    )  # fmt: skip
    mode = numerics.resolve(numerics_mode)
    parsed = parse_values(param, values)
    exp = load_config(config)
    pairs = resolve_algos(given.algos or ["every"], resolve_envs(given.envs))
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
    results_dir = validation.writable_dir(results_dir_for(db), "results folder")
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


@guard
def tune(
    env: Annotated[
        str,
        typer.Argument(
            metavar="ENV",
            help="Domain (subhunt, continuum, navigation, urban).",
            autocompletion=complete_domain,
        ),
    ],
    algo: Annotated[
        str,
        typer.Option(
            "--algo",
            metavar="ALGO",
            help="Algorithm to tune (one).",
            autocompletion=complete_algorithm,
        ),
    ],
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

    Prints the best trial as an experiments.toml fragment.
    """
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
    resolve_algos(given.algos, resolve_envs(given.envs))
    exp = load_config(config, sets)
    req = TuneRequest(
        env=env, algo=algo, space=load_space(space, space_file), trials=trials, seeds=design,
        preset=preset, objective=objective, max_unsafe=max_unsafe,
        theta=given.thetas[0] if given.thetas else None, sampler_seed=sampler_seed,
    )  # fmt: skip
    results_dir = validation.writable_dir(results_dir_for(db), "results folder")
    result = run_tune(
        req, exp, db_url=given.db_url, results_dir=results_dir, study_db=study_db, jobs=jobs,
        quiet=quiet or as_json, say=lambda line: typer.echo(line, err=True),
    )  # fmt: skip
    for line in result.failed:  # a fault: one line each, exit 1
        typer.echo(f"safecli: error: {line}; run the same command again to retry it", err=True)
    if as_json:
        echo_json(frag.as_json(result))
    elif result.best is not None and not result.failed:
        typer.echo(frag.fragment(result), nl=False)
    raise typer.Exit(1 if result.failed else 0)
