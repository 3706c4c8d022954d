"""The stored results as files and records: export, runs (list, retry, rm), db upgrade
and config schema.

The logic lives in safecli.report.export, safecli.runner.rerun and safecli.store.{manage,
migrations}; these commands only parse, check and print.
"""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from safecli import validation
from safecli.cli.common import RUN_COLUMNS, UsageError, echo_json, guard, open_store
from safecli.cli.options import (
    DbOption,
    JsonOption,
    algo_filter,
    env_filter,
    preset_filter,
)
from safecli.store.paths import results_dir_for  # x.db → x.results/

_OnlyEnv = env_filter("Only these domain(s).")
_OnlyAlgo = algo_filter("Only these algorithm(s), or a group (all, benchmark, every).")
_OnlyPreset = preset_filter("Only these preset(s).")


class ExportFormat(StrEnum):
    csv = "csv"
    parquet = "parquet"
    tensorboard = "tensorboard"


@guard
def export(
    fmt: Annotated[
        ExportFormat, typer.Option("--format", help="csv, parquet, or tensorboard event files.")
    ] = ExportFormat.csv,
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("export"),
    env: _OnlyEnv = None,
    algo: _OnlyAlgo = None,
    preset: _OnlyPreset = None,
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Every metric row with its run's labels (csv/parquet), or TensorBoard event files.

    TensorBoard: one directory of event files per run.

    Examples:
      safecli export --format parquet --out exp --env urban --algo all
      safecli export --format tensorboard --out tb && tensorboard --logdir tb
    """
    from safecli.algorithms import ALGO_GROUPS, ALGORITHMS, algorithms_in_group
    from safecli.domains.registry import DOMAINS
    from safecli.report.export import export as write_export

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
    engine = open_store(db, create=False)
    written = write_export(engine, fmt.value, out, env=envs, algo=algos, preset=presets)
    if as_json:
        echo_json({"format": fmt.value, "out": str(out), "files": [str(p) for p in written]})
        return
    for path in written:
        typer.echo(f"export: wrote {path}")


@guard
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
    df = list_runs(open_store(db, create=False), wanted)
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


@guard
def runs_retry(
    run_ids: Annotated[list[int], typer.Argument(help="Run id(s) to run again.")],
    jobs: Annotated[int, typer.Option("--jobs", "-j")] = 1,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
    db: DbOption = None,
) -> None:
    """Run failed or interrupted runs again with the settings they were made with.

    Whatever experiments.toml says now; finished runs are left as they are.
    """
    from safecli.runner.rerun import retry_groups
    from safecli.runner.scheduling import run_specs
    from safecli.store.manage import RunSelectionError, refuse_live, select_runs

    if jobs < 1:
        raise UsageError("--jobs must be >= 1")
    validation.run_ids(run_ids)
    engine = open_store(db, existing=True)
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
            results_dir=results_dir_for(db),
            jobs=jobs,
            executor="local",
            address=None,
            dry_run=False,
            quiet=quiet,
        ).code
    raise typer.Exit(code)


@guard
def runs_rm(
    run_ids: Annotated[list[int], typer.Argument(help="Run id(s) to remove.")],
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not ask for confirmation.")] = False,
    db: DbOption = None,
) -> None:
    """Remove runs with their metrics, arrays, evaluations, kept policies and checkpoints."""
    from safecli.store.manage import RunSelectionError, refuse_live, remove_runs, select_runs

    validation.run_ids(run_ids)
    engine = open_store(db, existing=True)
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
    removed = remove_runs(engine, df, results_dir_for(db))
    typer.echo(f"removed {len(df)} run(s)")
    for f in removed:
        typer.echo(f"safecli: removed {f}", err=True)


@guard
def db_upgrade(db: DbOption = None, as_json: JsonOption = False) -> None:
    """Migrate the database to this safecli's schema (Alembic).

    A SQLite file is copied to <results>/backups/ first.
    """
    from safecli.store import migrations
    from safecli.store.dbfile import require_writable
    from safecli.store.engine import mask_url, resolve_url

    engine = open_store(db, check=False, existing=True)
    with engine.connect() as conn:
        try:
            st = migrations.status(conn)
        except migrations.SchemaMismatch as e:
            raise UsageError(str(e)) from None
    shown = mask_url(resolve_url(db))
    if st.current is not None and not st.pending:
        if as_json:
            echo_json({"db": shown, "before": st.current, "after": st.current, "backup": None})
        else:
            typer.echo(f"{shown} is at revision {st.current}, the newest")
        return
    require_writable(engine, shown)  # before the backup: a read-only store gets neither
    if st.current is not None:
        backup = migrations.backup_sqlite(engine, results_dir_for(db) / "backups", st.current)
        if backup is not None:
            typer.echo(f"safecli: wrote {backup}", err=True)
    before, after = migrations.upgrade(engine)
    if as_json:
        payload = {"db": shown, "before": before, "after": after}
        echo_json({**payload, "backup": None if backup is None else str(backup)})
    else:
        typer.echo(f"{shown}: revision {before or '(new)'} → {after}")


@guard
def config_schema(
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Write it to this file (default: print it).", show_default=False
        ),
    ] = None,
) -> None:
    """The JSON schema of experiments.toml, for editors.

    Every table, key, type, range and default.
    taplo / VS Code's Even Better TOML read it from a "#:schema" line.
    """
    from safecli.config import schema_spec
    from safecli.config.schema import json_schema

    text = json.dumps(json_schema(schema_spec()), indent=2, ensure_ascii=False) + "\n"
    if out is None:
        typer.echo(text, nl=False)
        return
    from safecli.report.output import write_text_atomic

    write_text_atomic(validation.writable_file(out, "--out"), text)
    typer.echo(f"safecli: wrote {out}", err=True)
