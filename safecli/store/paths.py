"""Where a database's files live: its results folder.

A SQLite file ``DIR/NAME.db`` keeps everything that is not a table — kept policies,
resumable checkpoints, Two-DQN's shared stage 1, ground-truth caches, rendered reports —
in one folder beside it, ``DIR/NAME.results/`` (the default store
``results/safecli.db`` → ``results/safecli.results/``), so a database never scatters
folders into the directory that holds it and two databases there never share files.
A server database (PostgreSQL) or an in-memory one uses ``$SAFECLI_RESULTS``, else
``results/``.

The one definition of that rule: the CLI, the runner, the reports and the API all ask here.
What lies inside the folder is named in `safecli.core.layout`.
"""

from __future__ import annotations

import os
from pathlib import Path

from safecli.core.layout import REPORTS, RESULTS_SUFFIX


def results_dir_for(db: str | None) -> Path:
    """The results folder of database URL ``db`` (None: ``SAFECLI_DB`` or the default)."""
    from safecli.store.engine import parse_url, resolve_url

    return results_dir_of_url(parse_url(resolve_url(db)))


def results_dir_of(engine) -> Path:
    """The results folder of an open database (`report` and the API ask this way)."""
    return results_dir_of_url(engine.url)


def results_dir_of_url(url) -> Path:
    from safecli.store.urls import sqlite_path

    database = sqlite_path(url)  # the file itself, for ``file:PATH?uri=true`` URLs too
    if database:
        path = Path(database)
        return path.with_name(path.stem + RESULTS_SUFFIX)
    return Path(os.environ.get("SAFECLI_RESULTS", "results"))


def reports_dir_for(db: str | None) -> Path:
    """Where ``safecli report`` writes unless ``--out`` says otherwise."""
    return results_dir_for(db) / REPORTS
