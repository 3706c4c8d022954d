"""The Optuna side of a tuning study: its storage, its name, its deterministic proposals.

Storage. Optuna's RDB storage is an Alembic-managed schema of its own, with its own
``alembic_version`` table — the table safecli's migrations keep their revision in — so
the two cannot share one database, and safecli refuses a database holding tables it did
not make. The study therefore lives beside the store: ``<results folder>/optuna.db``
(``results/safecli.db`` → ``results/safecli.results/optuna.db``; a PostgreSQL store's
results folder is ``$SAFECLI_RESULTS`` or ``results/``), or in any database Optuna accepts
given with ``--study-db URL``. The study holds only the proposals and their scores: the
runs themselves, their metrics and policies are ordinary rows of the safecli store.

Determinism. Trial *k* of a study (its "slot") is proposed by a `TPESampler` seeded with
``(sampler seed, k)`` from the slots finished before it, so the same command on the same
machine proposes the same trials, and a resumed study proposes what an uninterrupted one
would have. A slot whose trial failed or was cut off is proposed again with the same
settings when the study resumes.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from safecli.validation import BadInput

INSTALL_HINT = "optuna is not installed: pip install safecli[tune]"
SLOT = "slot"  # the user attribute holding a trial's position in the study's sequence


def require_optuna():
    """The optuna module, or `BadInput` telling how to install it."""
    try:
        import optuna
    except ImportError:
        raise BadInput(INSTALL_HINT) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # safecli prints its own lines
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


def default_storage(results_dir: Path) -> str:
    return f"sqlite:///{Path(results_dir) / 'optuna.db'}"


def slot_seed(sampler_seed: int, slot: int) -> int:
    return int(np.random.SeedSequence([sampler_seed, slot]).generate_state(1)[0])


def sampler_for(sampler_seed: int, slot: int, constrained: bool):
    """Slot ``slot``'s TPE sampler; ``constrained``: it reads a trial's `UNSAFE_EXCESS`."""
    optuna = require_optuna()
    old_style = constrained and not hasattr(optuna.trial.Trial, "set_constraint")
    return optuna.samplers.TPESampler(
        seed=slot_seed(sampler_seed, slot), constraints_func=_excess if old_style else None
    )


UNSAFE_EXCESS = "unsafe_excess"  # mean unsafe % above the allowed: > 0 is infeasible


def constrain(trial, excess: float) -> None:
    """Record a trial's constraint before it is told (Optuna 5: on the trial itself; older:
    a user attribute the sampler's ``constraints_func`` reads back)."""
    trial.set_user_attr(UNSAFE_EXCESS, excess)
    if hasattr(trial, "set_constraint"):
        trial.set_constraint(UNSAFE_EXCESS, excess)


def _excess(frozen) -> list[float]:
    return [frozen.user_attrs[UNSAFE_EXCESS]]


def open_storage(url: str):
    """Optuna's RDB storage at ``url`` (a SQLite file's folder is made first)."""
    optuna = require_optuna()
    from safecli.store.urls import mask_url

    if url.startswith("sqlite:///"):
        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    try:
        return optuna.storages.RDBStorage(url)
    except Exception as e:  # a driver, a URL or a server problem: one line
        raise BadInput(f"--study-db {mask_url(url)}: {str(e).splitlines()[0]}") from None


def open_study(name: str, storage, direction: str, attrs: dict[str, Any]):
    """Create the study or load it; a study of that name made by another command (other
    attributes) is refused, never silently continued."""
    optuna = require_optuna()
    try:
        study = optuna.create_study(
            study_name=name, storage=storage, direction=direction, load_if_exists=True
        )
    except ValueError as e:
        raise BadInput(f"study {name}: {e}") from None
    if not study.user_attrs:
        for k, v in attrs.items():
            study.set_user_attr(k, v)
    elif study.user_attrs != attrs:
        raise BadInput(f"study {name} was made by another command; give another --study-db")
    return study


def reload(study, storage, sampler):
    """The same study with another sampler (one per slot)."""
    optuna = require_optuna()
    return optuna.load_study(study_name=study.study_name, storage=storage, sampler=sampler)


def slots(study) -> tuple[dict[int, Any], dict[int, Any]]:
    """(slot → its complete trial, slot → the last unfinished trial of a slot with none).

    A running trial left by a process that died (one process per study) is marked failed
    here, so it is proposed again."""
    optuna = require_optuna()
    state = optuna.trial.TrialState
    done: dict[int, Any] = {}
    open_: dict[int, Any] = {}
    for t in study.get_trials(deepcopy=False):
        slot = t.user_attrs.get(SLOT)
        if slot is None:
            continue
        if t.state == state.COMPLETE:
            done[slot] = t
        elif t.state in (state.RUNNING, state.FAIL):
            if t.state == state.RUNNING:
                study.tell(t.number, state=state.FAIL)
            open_[slot] = t
        elif t.state == state.WAITING:
            open_[slot] = t
    return done, {s: t for s, t in open_.items() if s not in done}
