"""What there is: the runs in a database (status), the domains, the algorithms, and a
domain's value-iteration model (groundtruth)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from safecli import validation
from safecli.cli.common import (
    RUN_COLUMNS,
    UsageError,
    guard,
    open_store,
    resolve_envs,
    stdout_console,
)
from safecli.cli.options import ConfigOption, DbOption, JsonOption, complete_domain
from safecli.store.paths import results_dir_for  # x.db → x.results/


@guard
def status(db: DbOption = None, as_json: JsonOption = False, config: ConfigOption = None) -> None:
    """Runs in the database by status, with progress; interrupted runs are shown as such."""
    from safecli.store.engine import mask_url, resolve_url
    from safecli.store.queries import runs_frame

    validation.database(db, writes=False)
    engine = open_store(db, create=False)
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
    stdout_console().print(table)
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


@guard
def envs(as_json: JsonOption = False) -> None:
    """The domains: name, display name, gymnasium id, availability, outcome labels."""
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
        typer.echo(f"{r['name']:<11} {r['title']:<27} {r['gym_id']}{mark}")
    # Every domain ends its episodes the same ways (domains.base.OUTCOME_LABELS).
    outcomes = sorted({"/".join(r["outcomes"]) for r in rows})
    typer.echo(f"\noutcomes: {', '.join(outcomes)}")


@guard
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


@guard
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
    """Solve a domain's model by value iteration (or load the cached one); print its summary."""
    from safecli.groundtruth import has_ground_truth, load_or_solve

    resolve_envs([env])
    if not has_ground_truth(env):
        raise UsageError(f"domain {env!r} has no value-iteration model")
    summary = load_or_solve(env, results_dir_for(db)).summary()
    if as_json:
        typer.echo(json.dumps(summary, default=float))
        return
    for k, v in summary.items():
        typer.echo(f"{k:<22} {v}")
