"""What every command shares: the store it opens, the one-line errors, printing.

`guard` wraps each command: bad input is one line on stderr with exit code 2, a fault one
line with exit code 1.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer

from safecli import validation
from safecli.core import numerics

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


def load_config(config: Path | None, overrides: list[str] | None = None):
    from safecli.config import default_config_path, load_experiments

    return load_experiments(config or default_config_path(), overrides)


def stdout_console():
    """A rich console on stdout as wide as the terminal (or $COLUMNS); piped, wide enough
    that nothing is cut (there is no terminal width to respect)."""
    from rich.console import Console

    console = Console()
    if console.is_terminal or os.environ.get("COLUMNS"):
        return console
    return Console(width=200)


def echo_json(payload) -> None:
    typer.echo(json.dumps(payload, indent=2, default=float))


def open_store(db: str | None, *, create: bool = True, check: bool = True, existing: bool = False):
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


def resolve_envs(names: list[str]) -> list[str]:
    from safecli.runner import plan

    return plan.resolve_envs(names)


def resolve_algos(names: list[str], envs: list[str]) -> list[tuple[str, list[str]]]:
    """Each algorithm with the domains it runs on (``all`` skips impossible pairs)."""
    from safecli.runner import plan

    notes: list[str] = []
    pairs = plan.resolve_algos(names, envs, notes)
    for note in notes:
        typer.echo(f"safecli: note: {note}", err=True)
    return pairs


def guard(fn):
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
        except BrokenPipeError:  # stdout's reader has gone (`| head`): main exits quietly
            raise
        except Exception as e:  # a fault, not bad input (an EOFError is no Ctrl-C either)
            if faults.debugging():
                raise
            fail(faults.fault_message(e, resolve_url(kwargs.get("db"))), 1)

    return wrapper
