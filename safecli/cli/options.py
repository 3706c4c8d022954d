"""The command line's shared options, defined once (Typer's ``Annotated`` form).

``run`` and ``sweep-theta`` take the same training option set (`TrainingOptions`), so
their names, help texts and defaults cannot drift apart; every command takes `DbOption`
and `ConfigOption`. A cli-side module: only the CLI imports Typer.
"""

from __future__ import annotations

import subprocess
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

# Help texts are plain text: Typer's rich markup would eat anything in [brackets].
DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        metavar="URL",
        envvar="SAFECLI_DB",
        show_envvar=True,
        help="SQLAlchemy URL of the result store (default: sqlite:///results/safecli.db). "
        "A new SQLite file's folder must exist; only the default results/ is created.",
        show_default=False,
    ),
]
ConfigOption = Annotated[
    Path | None,
    typer.Option(
        "--config",
        metavar="FILE",
        help="experiments.toml to use (default: ./experiments.toml, else the packaged one).",
        show_default=False,
    ),
]
JsonOption = Annotated[
    bool, typer.Option("--json", help="Machine-readable JSON on stdout (notes stay on stderr).")
]


class KeptNetwork(StrEnum):
    """Which kept network of a finished run `evaluate` and `watch` use."""

    last = "last"
    best = "best"


KeptNetworkOption = Annotated[
    KeptNetwork,
    typer.Option(
        "--deploy",
        help="The kept network: the last iterate, or the best checkpoint (kept by runs "
        "with deploy_best = true).",
    ),
]


# ---- shell completion: the names a value can take (imported only when completing) ------
def _last_item(incomplete: str) -> tuple[str, str]:
    """``"dqn,two"`` → ``("dqn,", "two")``: comma lists complete their last item."""
    head, sep, tail = incomplete.rpartition(",")
    return head + sep, tail


def _complete(names: list[str], incomplete: str) -> list[str]:
    head, tail = _last_item(incomplete)
    return [head + n for n in names if n.startswith(tail)]


def complete_domain(incomplete: str) -> list[str]:
    from safecli.domains.registry import DOMAINS

    return _complete([*DOMAINS, "all"], incomplete)


def complete_algorithm(incomplete: str) -> list[str]:
    from safecli.algorithms import ALGO_GROUPS, ALGORITHMS

    return _complete([*ALGORITHMS, *ALGO_GROUPS], incomplete)


def complete_report(incomplete: str) -> list[str]:
    from safecli.report import REPORTS

    names = (*REPORTS, "mask", "paired", "mask-rules", "confirmation")
    return [n for n in names if n.startswith(incomplete)]


class Executor(StrEnum):
    """Where `run`'s jobs execute."""

    local = "local"
    ray = "ray"


class FigureStyle(StrEnum):
    """`report --style` (safecli.report.plotting.STYLES: a test keeps the two equal)."""

    screen = "screen"
    paper = "paper"


# ---- selecting stored runs: the same four filters, each command saying what they select ---
def _list_filter(flag: str, metavar: str, help: str, complete=None) -> Any:
    """A repeatable, comma-separated selection option (no default shown)."""
    return Annotated[
        list[str] | None,
        typer.Option(flag, metavar=metavar, help=help, show_default=False, autocompletion=complete),
    ]


def env_filter(help: str) -> Any:
    """``--env ENV[,ENV…]``: runs of these domain(s)."""
    return _list_filter("--env", "ENV[,ENV…]", help, complete_domain)


def algo_filter(help: str) -> Any:
    """``--algo ALGO[,ALGO…]``: runs of these algorithm(s) or group(s)."""
    return _list_filter("--algo", "ALGO[,ALGO…]", help, complete_algorithm)


def preset_filter(help: str) -> Any:
    """``--preset PRESET[,PRESET…]``: runs of these preset(s)."""
    return _list_filter("--preset", "PRESET[,PRESET…]", help)


def seed_filter(help: str) -> Any:
    """``--seed SEED``: numbers, lists and ranges (repeatable)."""
    return _list_filter("--seed", "SEED", help)


# ---- the training option set of `run` and `sweep-theta` ----------------------------------
EnvsOption = Annotated[
    list[str] | None,
    typer.Option(
        "--env",
        metavar="ENV[,ENV…]",
        help="Domain(s), comma-separated, or all (subhunt, continuum, navigation, urban).",
        show_default=False,
        autocompletion=complete_domain,
    ),
]
AlgosOption = Annotated[
    list[str] | None,
    typer.Option(
        "--algo",
        "--algos",
        metavar="ALGO[,ALGO…]",
        autocompletion=complete_algorithm,
        help="Algorithm(s), comma-separated, or a group: all (the paper's: dqn, two-dqn, "
        "joint-dqn, vi-dqn where the domain has a model), benchmark (adds the baselines), "
        "every (adds tabular-safety). Default: run all; sweep-theta dqn,vi-dqn,two-dqn.",
        show_default=False,
    ),
]
ThetasOption = Annotated[
    list[str] | None,
    typer.Option(
        "--theta",
        "--thetas",
        metavar="θ[,θ…]",
        help="Safety threshold(s) θ in [0, 1] for masked algorithms, comma-separated or "
        "repeated (run: the config's list; sweep-theta: 0.95,0.96,0.97,0.98,0.99).",
        show_default=False,
    ),
]
SeedsOption = Annotated[
    int | None,
    typer.Option(
        "--seeds", help="Number of seeds 0..N-1 (default: the config's).", show_default=False
    ),
]
SeedOption = Annotated[
    list[str] | None,
    typer.Option(
        "--seed",
        metavar="SEED",
        help="Run exactly these seed(s): numbers, lists and ranges, e.g. 3 or 1000-1019,2000 "
        "(repeatable).",
        show_default=False,
    ),
]
PresetOption = Annotated[str, typer.Option("--preset", help="Preset of experiments.toml.")]
JobsOption = Annotated[int, typer.Option("--jobs", "-j", help="Jobs in parallel.")]
ExecutorOption = Annotated[
    Executor, typer.Option("--executor", help="Where jobs run: local processes, or ray.")
]
AddressOption = Annotated[
    str | None,
    typer.Option("--address", help="Ray cluster address (--executor ray).", show_default=False),
]
DryRunOption = Annotated[
    bool, typer.Option("--dry-run", help="List the runs and the projected time; train nothing.")
]
LogOption = Annotated[
    list[str] | None,
    typer.Option(
        "--log",
        metavar="TRACKER",
        help="Stream each run's metrics to a tracker while it trains: tensorboard (event "
        "files under the results folder's tensorboard/, the tags of export --format "
        "tensorboard); repeatable.",
        show_default=False,
    ),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")]
NumericsOption = Annotated[
    str | None,
    typer.Option(
        "--numerics",
        help="fast (the default: MKL's kernels for this CPU, the same numbers run after run "
        "on one machine) or reproducible (one code path on every x86 CPU, the same numbers "
        "across machines; slower). Default: $SAFECLI_NUMERICS, else fast.",
        show_default=False,
    ),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override a setting of experiments.toml, KEY=VALUE with KEY its dotted path "
        "(e.g. domains.urban.lr=5e-4, defaults.train_steps=1000, "
        "presets.quick.algos.two-dqn.stage1_steps=500); repeatable; part of the runs' "
        "identity.",
        show_default=False,
    ),
]


# ---- --version ------------------------------------------------------------------------------
def version_text() -> str:
    """``safecli X.Y.Z``, with the git commit when the package runs from a checkout."""
    import safecli

    root = Path(safecli.__file__).resolve().parents[1]  # the folder that holds the package
    commit = None
    if (root / ".git").exists():  # a checkout, not an installed wheel inside another repo
        try:
            res = subprocess.run(
                ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
                capture_output=True,
                text=True,
                timeout=10,
            )
            commit = res.stdout.strip() if res.returncode == 0 else None
        except (OSError, subprocess.SubprocessError):
            commit = None
    return f"safecli {safecli.__version__}" + (f" (git {commit})" if commit else "")


def _show_version(value: bool) -> None:
    if value:
        typer.echo(version_text())
        raise typer.Exit()


VersionOption = Annotated[
    bool,
    typer.Option(
        "--version",
        callback=_show_version,
        is_eager=True,
        help="Print the version (and git commit) and exit.",
    ),
]
