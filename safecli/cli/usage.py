"""Typer/Click usage errors in safecli's one-line form.

Click answers a bad option with a boxed usage block on stderr; safecli's contract for bad
input is one line (``safecli: error: …``) and exit code 2, whether Click or safecli's own
validation found the problem. `OneLineGroup` runs Click non-standalone and prints its
errors that way; everything else (help, exit codes of commands) behaves as before.
"""

from __future__ import annotations

import sys
from typing import Any

import typer
import typer.core

# The Click that Typer runs on (recent Typer vendors its own copy, so plain `import click`
# would catch nothing): found through an exception class Typer re-exports.
_exc = sys.modules[typer.BadParameter.__module__]


# Click's control flow (exit codes, aborts, usage errors): passed through, never a fault.
CLICK_CONTROL = (typer.Exit, typer.Abort, _exc.ClickException)


def one_line(message: str) -> str:
    return " ".join(str(message).split())


def _hide_flag_types(command: Any) -> None:
    """A flag takes no value: show no ``<bool>`` type beside it in help (its --help too)."""
    helper = command.get_help_option(typer.Context(command))
    for param in [*command.params, *([helper] if helper is not None else [])]:
        if getattr(param, "is_flag", False) and param.metavar is None:
            param.metavar = ""
    for sub in getattr(command, "commands", {}).values():
        _hide_flag_types(sub)


class OneLineGroup(typer.core.TyperGroup):
    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        _hide_flag_types(self)
        try:
            rv: Any = super().main(
                args=args,
                prog_name=prog_name,
                complete_var=complete_var,
                standalone_mode=False,
                **extra,
            )
        except _exc.NoArgsIsHelpError as e:
            text = e.format_message()  # Typer's rich help has printed itself already
            if text.strip():
                typer.echo(text)
            rv = 2
        except _exc.ClickException as e:
            where = ""
            ctx = getattr(e, "ctx", None)
            if ctx is not None and ctx.info_name and ctx.parent is not None:
                where = f"{ctx.info_name}: "
            typer.echo(f"safecli: error: {where}{one_line(e.format_message())}", err=True)
            rv = 2
        except typer.Abort:
            typer.echo("safecli: error: interrupted", err=True)
            rv = 130
        code = rv if isinstance(rv, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code
