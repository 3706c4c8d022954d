"""The ``safecli`` command line (Typer). Thin: parse, call the library, print.

Every command takes ``--db URL`` (or ``SAFECLI_DB``) and ``--config FILE``. Bad input —
an unknown domain or algorithm, θ outside [0, 1], a malformed experiments.toml, an
unreachable database — prints one line on stderr and exits with code 2, before anything
is written. A reader that leaves early (``| head``) ends a command quietly, exit code 141.

The commands live in one module per group — train (run, sweep-theta, sweep, tune),
listing (status, envs, algos, groundtruth), reports, kept_policies (evaluate, watch),
manage (export, runs, db, config) — and are put together here, in the order
``safecli --help`` lists them.
"""

from __future__ import annotations

import os
import sys
from typing import Annotated, NoReturn

import typer

from safecli.cli import kept_policies, listing, manage, reports, train
from safecli.cli.options import VersionOption
from safecli.cli.usage import OneLineGroup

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


# Each named after its function (sweep_theta: sweep-theta), in the order of the help page.
COMMANDS = (
    train.run, listing.status, reports.report, listing.envs, listing.algos,
    listing.groundtruth, train.sweep_theta, train.sweep, train.tune, manage.export,
    kept_policies.evaluate, kept_policies.watch,
)  # fmt: skip
for command in COMMANDS:
    app.command()(command)

runs_app = typer.Typer(no_args_is_help=True, help="List, retry and remove individual runs.")
runs_app.command("list")(manage.runs_list)
runs_app.command("retry")(manage.runs_retry)
runs_app.command("rm")(manage.runs_rm)
app.add_typer(runs_app, name="runs")

db_app = typer.Typer(no_args_is_help=True, help="The result store's schema.")
db_app.command("upgrade")(manage.db_upgrade)
app.add_typer(db_app, name="db")

config_app = typer.Typer(no_args_is_help=True, help="The experiments file's schema.")
config_app.command("schema")(manage.config_schema)
app.add_typer(config_app, name="config")


# A reader that leaves early (``safecli algos | head -1``) is no fault: the command exits
# quietly with 128 + SIGPIPE, the status a shell shows for a C tool killed by SIGPIPE
# (``git log | head``), so ``set -o pipefail`` still sees that the output was cut short.
# Python ignores SIGPIPE, so a write raises BrokenPipeError instead; SIGPIPE is not set
# back to its default, which would also kill a run mid-write when a socket closes.
STDOUT_CLOSED_EXIT = 128 + 13


def _stdout_closed(e: BaseException) -> bool:
    """Whether ``e`` ends a command because its stdout's reader has gone: the EPIPE itself,
    or Typer's exit from it (Typer answers an EPIPE with exit 1 from within its handler,
    so the EPIPE is that exit's context)."""
    return isinstance(e, BrokenPipeError) or (
        isinstance(e, SystemExit) and isinstance(e.__context__, BrokenPipeError)
    )


def _exit_stdout_closed() -> NoReturn:
    # What is still buffered would meet the closed pipe again at interpreter exit
    # ("Exception ignored ... BrokenPipeError"): stdout goes to the null device instead.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # a stdout with no file descriptor
        pass
    sys.exit(STDOUT_CLOSED_EXIT)


def main() -> None:
    try:
        try:
            app()
        finally:
            sys.stdout.flush()  # the last buffered lines meet a closed pipe here, not at exit
    except SystemExit as e:
        if _stdout_closed(e):
            _exit_stdout_closed()
        raise
    except BrokenPipeError:
        _exit_stdout_closed()
    except Exception as e:  # last resort: never a traceback for the user
        from safecli.cli import faults

        if faults.debugging():
            raise
        typer.echo(f"safecli: error: {faults.fault_message(e)}", err=True)
        sys.exit(1)
