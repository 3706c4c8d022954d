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

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Safe RL with learned safety masks: train, evaluate, and report (Zhan et al.).",
    pretty_exceptions_enable=False,
)

DbOption = Annotated[
    str | None, typer.Option("--db", help="SQLAlchemy URL of the result store [env SAFECLI_DB].")
]
ConfigOption = Annotated[
    Path | None, typer.Option("--config", help="experiments.toml to use.", show_default=False)
]
JsonOption = Annotated[bool, typer.Option("--json", help="Machine-readable JSON output.")]


class UsageError(Exception):
    """Bad input: reported as one line on stderr, exit code 2."""


def fail(message: str, code: int = 2) -> None:
    typer.echo(f"safecli: error: {message}", err=True)
    raise typer.Exit(code)


def _load_config(config: Path | None):
    from safecli.config import default_config_path, load_experiments

    return load_experiments(config or default_config_path())


def _engine(db: str | None, *, create: bool = True):
    from safecli.store.engine import make_engine

    return make_engine(db, create=create)


def _results_dir(db: str | None) -> Path:
    """Checkpoints and caches live beside a SQLite file, else in $SAFECLI_RESULTS or results/."""
    from sqlalchemy.engine import make_url

    from safecli.store.engine import resolve_url

    url = make_url(resolve_url(db))
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        return Path(url.database).parent
    return Path(os.environ.get("SAFECLI_RESULTS", "results"))


def _split(values: list[str] | None) -> list[str]:
    out: list[str] = []
    for v in values or []:
        out.extend(x.strip() for x in v.split(",") if x.strip())
    return out


def _resolve_envs(names: list[str]) -> list[str]:
    from safecli.domains.registry import DOMAINS, available_domains

    if not names or names == ["all"]:
        # "all" means the paper's domains that exist; the slow third-party one is opt-in.
        return [d for d in available_domains() if d != "highway"]
    for n in names:
        if n not in DOMAINS:
            raise UsageError(f"unknown domain {n!r} (known: {', '.join(DOMAINS)})")
        if n not in available_domains():
            raise UsageError(f"domain {n!r} is not available in this install")
    return names


def _resolve_algos(names: list[str], envs: list[str]) -> list[tuple[str, list[str]]]:
    """Each algorithm with the domains it runs on (``all`` skips impossible pairs)."""
    from safecli.agents.registry import ALGO_INFO
    from safecli.groundtruth import has_ground_truth

    def possible(algo: str, env: str) -> bool:
        if algo == "vi-dqn":
            return has_ground_truth(env)
        if algo == "tabular-safety":
            return env == "subhunt" and _tabular_available()
        return True

    if not names or names == ["all"]:
        chosen = [a for a in ALGO_INFO]
        return [(a, [e for e in envs if possible(a, e)]) for a in chosen]
    out = []
    for a in names:
        if a not in ALGO_INFO:
            raise UsageError(f"unknown algorithm {a!r} (known: {', '.join(ALGO_INFO)})")
        ok = [e for e in envs if possible(a, e)]
        if not ok:
            raise UsageError(f"algorithm {a!r} cannot run on {', '.join(envs)}")
        if len(ok) < len(envs):
            skipped = ", ".join(e for e in envs if e not in ok)
            typer.echo(f"safecli: note: {a} skipped on {skipped} (no model)", err=True)
        out.append((a, ok))
    return out


def _expand(exp, pairs: list[tuple[str, list[str]]], preset: str, thetas: list[float] | None):
    """Run specs for each algorithm on the domains it can run on."""
    from safecli.config import expand_runs

    return [spec for a, envs in pairs for spec in expand_runs(exp, envs, [a], preset, thetas)]


def _tabular_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("safecli.agents.tabular") is not None


def _guard(fn):
    """Turn expected failures into one line on stderr and exit code 2."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from safecli.config import ConfigError
        from safecli.domains.registry import UnknownDomainError
        from safecli.store.engine import StoreError

        try:
            return fn(*args, **kwargs)
        except (UsageError, ConfigError, StoreError) as e:
            fail(str(e))
        except UnknownDomainError as e:
            fail(str(e.args[0]))
        except KeyboardInterrupt:
            fail("interrupted; run the same command again to resume", 130)

    return wrapper


# ---------------------------------------------------------------------------------------------
@app.command()
@_guard
def run(
    env: Annotated[
        list[str], typer.Option("--env", help="Domain(s), comma-separated, or 'all'.")
    ] = ["all"],  # noqa: B006
    algo: Annotated[
        list[str], typer.Option("--algo", help="Algorithm(s), comma-separated, or 'all'.")
    ] = ["all"],  # noqa: B006
    theta: Annotated[
        list[float] | None,
        typer.Option(
            "--theta",
            help="Safety threshold(s) θ in [0, 1] for masked algorithms (default: config list).",
        ),
    ] = None,
    seeds: Annotated[
        int | None, typer.Option("--seeds", help="Number of seeds 0..N-1 (default: the config's).")
    ] = None,
    seed: Annotated[
        list[int] | None, typer.Option("--seed", help="Run exactly these seed(s).")
    ] = None,
    preset: Annotated[str, typer.Option("--preset", help="Preset of experiments.toml.")] = "paper",
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", help="Jobs in parallel (local processes).")
    ] = 1,
    executor: Annotated[str, typer.Option("--executor", help="'local' or 'ray'.")] = "local",
    address: Annotated[
        str | None, typer.Option("--address", help="Ray cluster address (ray executor).")
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="List the runs and the projected time; train nothing.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
    db: DbOption = None,
    config: ConfigOption = None,
) -> None:
    """Train and evaluate every domain × algorithm × θ × seed asked for; resume or skip
    what the database already holds."""
    from safecli.config import check_theta

    exp = _load_config(config)
    envs = _resolve_envs(_split(env))
    pairs = _resolve_algos(_split(algo), envs)
    thetas = [check_theta(t) for t in theta] if theta else None
    if jobs < 1:
        raise UsageError("--jobs must be >= 1")
    if seeds is not None and seeds < 1:
        raise UsageError("--seeds must be >= 1")
    if executor not in ("local", "ray"):
        raise UsageError(f"unknown executor {executor!r} (local, ray)")
    specs = _expand(exp, pairs, preset, thetas)
    if not specs:
        raise UsageError("nothing to run for that choice of domains and algorithms")
    from safecli.runner.scheduling import run_specs

    code = run_specs(
        specs,
        seeds_override=seed,
        n_seeds=seeds,
        db=db,
        results_dir=_results_dir(db),
        jobs=jobs,
        executor=executor,
        address=address,
        dry_run=dry_run,
        quiet=quiet,
    )
    raise typer.Exit(code)


@app.command()
@_guard
def status(db: DbOption = None, as_json: JsonOption = False, config: ConfigOption = None) -> None:
    """Runs in the database by status, with progress; interrupted runs are shown as such."""
    from safecli.store.engine import mask_url, resolve_url
    from safecli.store.queries import runs_frame

    engine = _engine(db, create=False)
    df = runs_frame(engine)
    if as_json:
        rows = (
            []
            if df.empty
            else df[
                [
                    "env",
                    "algo",
                    "theta",
                    "seed",
                    "preset",
                    "config_hash",
                    "status",
                    "step",
                    "total_steps",
                    "error",
                ]
            ]
        )
        payload = {
            "db": mask_url(resolve_url(db)),
            "runs": [] if df.empty else json.loads(rows.to_json(orient="records")),
        }
        typer.echo(json.dumps(payload, indent=2))
        return
    if df.empty:
        typer.echo(f"no runs in {mask_url(resolve_url(db))}")
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"runs in {mask_url(resolve_url(db))}")
    for col in (
        "env",
        "algo",
        "θ",
        "preset",
        "configs",
        "seeds",
        "done",
        "running",
        "interrupted",
        "failed",
        "pending",
        "steps",
    ):
        table.add_column(col, no_wrap=True)
    df["theta_s"] = df["theta"].map(lambda t: "-" if t != t or t is None else f"{t:g}")
    # "configs" > 1: experiments.toml changed between runs of a cell (reports show the newest).
    for (env_, algo_, th, preset_), g in df.groupby(
        ["env", "algo", "theta_s", "preset"], sort=True
    ):
        counts = g["status"].value_counts()
        prog = g["step"].sum() / max(1, g["total_steps"].sum())
        table.add_row(
            env_,
            algo_,
            th,
            preset_,
            str(g["config_hash"].nunique()),
            str(len(g)),
            *(
                str(counts.get(s, 0))
                for s in ("finished", "running", "interrupted", "failed", "pending")
            ),
            f"{100 * prog:.0f} %",
        )
    Console(width=max(120, Console().width)).print(table)
    failed = df[df["status"] == "failed"]
    for r in failed.itertuples():
        first = (r.error or "").splitlines()[0] if r.error else ""
        typer.echo(f"failed: {r.env}/{r.algo} seed {r.seed}: {first}", err=True)


class ReportFormat(StrEnum):
    md = "md"
    csv = "csv"
    json = "json"
    tex = "tex"


class Deploy(StrEnum):
    last = "last"
    best = "best"


@app.command()
@_guard
def report(
    name: Annotated[str, typer.Argument(help="table1, fig1, fig2, fig3, fig4, fig5, fig7 or all.")],
    fmt: Annotated[
        list[ReportFormat] | None,
        typer.Option("--format", help="Table format(s): md, csv, json, tex (default md; printed)."),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("reports"),
    deploy: Annotated[
        Deploy,
        typer.Option("--deploy", help="table1: the last iterate, or the best checkpoint."),
    ] = Deploy.last,
    db: DbOption = None,
    config: ConfigOption = None,
) -> None:
    """Render a table or figure of the paper from the database."""
    from safecli.report import render

    engine = _engine(db, create=False)
    formats = [f.value for f in fmt] if fmt else None
    try:
        printed = render(name, engine, out, formats, deploy.value)
    except KeyError as e:
        raise UsageError(str(e.args[0])) from None
    if printed:
        typer.echo(printed)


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
    """The algorithms and what each does."""
    from safecli.agents.registry import ALGO_INFO
    from safecli.config import MASKED_ALGORITHMS

    rows = [
        {"name": k, "masked": k in MASKED_ALGORITHMS, "description": v}
        for k, v in ALGO_INFO.items()
    ]
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    for r in rows:
        typer.echo(f"{r['name']:<15} {r['description']}")


@app.command()
@_guard
def groundtruth(
    env: Annotated[str, typer.Argument(help="subhunt, continuum or urban.")],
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
    env: Annotated[str, typer.Argument(help="Domain (the paper: urban).")],
    thetas: Annotated[list[float] | None, typer.Option("--thetas", help="θ values.")] = None,
    algos_: Annotated[
        list[str] | None, typer.Option("--algos", help="Algorithms (default dqn, vi-dqn, two-dqn).")
    ] = None,
    seeds: Annotated[int | None, typer.Option("--seeds")] = None,
    preset: Annotated[str, typer.Option("--preset")] = "paper",
    jobs: Annotated[int, typer.Option("--jobs", "-j")] = 1,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
    db: DbOption = None,
    config: ConfigOption = None,
) -> None:
    """Schedule exactly the runs of the θ sweep (Figure 7), skipping finished ones.

    Two-DQN trains its θ-independent stage 1 once per seed and reuses it for every θ."""
    from safecli.config import check_theta
    from safecli.runner.scheduling import run_specs

    exp = _load_config(config)
    envs_ = _resolve_envs([env])
    chosen = _split(algos_) or ["dqn", "vi-dqn", "two-dqn"]
    pairs = _resolve_algos(chosen, envs_)
    values = [check_theta(t) for t in (thetas or [0.95, 0.96, 0.97, 0.98, 0.99])]
    specs = _expand(exp, pairs, preset, values)
    code = run_specs(
        specs,
        seeds_override=None,
        n_seeds=seeds,
        db=db,
        results_dir=_results_dir(db),
        jobs=jobs,
        executor="local",
        address=None,
        dry_run=False,
        quiet=quiet,
    )
    raise typer.Exit(code)


def main() -> None:
    try:
        app()
    except SystemExit:
        raise
    except Exception as e:  # last resort: never a traceback for the user
        if os.environ.get("SAFECLI_DEBUG"):
            raise
        typer.echo(f"safecli: error: {type(e).__name__}: {e}", err=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
