"""The one validation path for every command's input: names, counts, seeds, θ, files,
folders and database URLs.

Each check raises `BadInput` (a `ValueError`) whose message is one line naming the
option or file and what is wrong; the CLI prints it and exits with code 2. Checks read,
never write: a command validates everything it was given before it creates a file, a
folder or a database row. ``run``, ``sweep-theta`` and any later command that trains go
through `check_training_inputs`; other commands use the single checks they need.
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safecli.core.bounds import MAX_EPISODES, MAX_SEEDS, MAX_THETAS, THETA, normal_theta

MAX_JOBS = 256
MAX_SEED_VALUE = 2**32 - 1  # numpy's SeedSequence entropy per word
MAX_RUN_ID = 2**63 - 1  # the store's integer key (int64)
MAX_WATCH_EPISODES = 100  # each one is drawn into the GIF
MAX_CONFIG_BYTES = 1 << 20
MAX_CONFIG_DEPTH = 8  # presets.P.domains.D.algos.A.key is 6 deep


class BadInput(ValueError):
    """Bad input: reported as one line on stderr, exit code 2, nothing written."""


def names(values: Sequence[str] | None, option: str) -> list[str]:
    """Comma-separated names; an empty or separator-only value is an error, never 'all'
    (``--env "$UNSET"`` must not train everything)."""
    out: list[str] = []
    for value in values or []:
        parts = [p.strip() for p in str(value).split(",")]
        if not any(parts):
            raise BadInput(
                f"{option}: empty value {value!r}; give one or more names, comma-separated, "
                "or 'all'"
            )
        out.extend(p for p in parts if p)
    return out


def count(value: int | None, option: str, low: int, high: int) -> int | None:
    if value is not None and not low <= value <= high:
        raise BadInput(f"{option} must be between {low} and {high}, got {value}")
    return value


def seed_values(values: Sequence[int | str] | None, option: str = "--seed") -> list[int] | None:
    """Seeds given as numbers, comma-separated lists and ``a-b`` ranges (both ends in):
    ``--seed 3 --seed 1000-1019,2000``. The count is checked before a range is expanded."""
    if not values:
        return None
    spans: list[tuple[int, int]] = []
    for value in values:
        for item in str(value).split(","):
            lo, dash, hi = item.strip().partition("-")
            try:
                first, last = (int(lo), int(hi)) if dash else (int(lo), int(lo))
            except ValueError:
                raise BadInput(f"{option}: {item.strip()!r} is not a seed or a range a-b") from None
            for s in (first, last):
                if not 0 <= s <= MAX_SEED_VALUE:
                    raise BadInput(f"{option} must be between 0 and {MAX_SEED_VALUE}, got {s}")
            if first > last:
                raise BadInput(f"{option}: range {item.strip()!r} runs backwards")
            spans.append((first, last))
    if sum(b - a + 1 for a, b in spans) > MAX_SEEDS:
        raise BadInput(f"{option}: at most {MAX_SEEDS} seeds")
    return list(dict.fromkeys(s for a, b in spans for s in range(a, b + 1)))


def thetas(values: Sequence[float] | None, option: str) -> list[float] | None:
    if not values:
        return None
    if len(values) > MAX_THETAS:
        raise BadInput(f"{option}: at most {MAX_THETAS} values, got {len(values)}")
    for t in values:
        if isinstance(t, bool) or not isinstance(t, int | float):
            raise BadInput(f"{option}: θ must be a number in [0, 1], got {t!r}")
        found = THETA.message(option, float(t))
        if found:
            raise BadInput(found)
    return list(dict.fromkeys(normal_theta(t) for t in values))  # -0.0 and 0.0 are one θ


def eval_seed(value: int, option: str = "--eval-seed") -> int:
    """An evaluation stream's number: one word of numpy's seed entropy."""
    if not 0 <= value <= MAX_SEED_VALUE:
        raise BadInput(f"{option} must be between 0 and {MAX_SEED_VALUE}, got {value}")
    return value


def episodes(value: int | None, option: str = "--episodes", high: int = MAX_EPISODES) -> int | None:
    """An episode count: bounded, so a typo is refused before anything is played."""
    return count(value, option, 1, high)


def run_ids(values: Sequence[int], option: str = "run id") -> list[int]:
    """Run ids as the store keys them (positive int64)."""
    for v in values:
        if not 1 <= v <= MAX_RUN_ID:
            raise BadInput(f"{option} must be between 1 and {MAX_RUN_ID}, got {v}")
    return list(values)


def theta_list(values: Sequence[str] | None, option: str) -> list[float] | None:
    """θ values given as text, comma-separated or repeated (``--theta 0.9,0.99``)."""
    if not values:
        return None
    out = []
    for part in names(values, option):
        try:
            out.append(float(part))
        except ValueError:
            raise BadInput(f"{option}: {part!r} is not a number (θ in [0, 1])") from None
    return out


def choice(value: str, option: str, allowed: Iterable[str]) -> str:
    allowed = list(allowed)
    if value not in allowed:
        raise BadInput(f"{option}: unknown value {value!r} (one of: {', '.join(allowed)})")
    return value


def writable_dir(path: Path, what: str, *, create_parents: bool = True) -> Path:
    """A folder that exists and is writable, or can be made inside one that is.

    ``create_parents=False`` (a folder the user named, ``--out``): only the last part may
    be missing — a mistyped parent is an error, not a tree made at the filesystem root.
    Writability is probed with an unnamed temporary file, so a pseudo file system
    (/proc, /sys) or a read-only mount is caught even for root, and nothing is left."""
    path = Path(path)
    _check_name_lengths(path, what)
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        where = "" if probe == path else f" (its parent {probe} is a file)"
        raise BadInput(f"{what} {path}: not a folder{where}")
    if not create_parents and probe not in (path, path.parent):
        raise BadInput(
            f"{what} {path}: the folder {path.parent} does not exist; create it first "
            "or name a folder inside an existing one"
        )
    if not os.access(probe, os.W_OK | os.X_OK) or not _can_create_in(probe):
        raise BadInput(f"{what} {path}: not writable ({probe} is read-only for this user)")
    return path


def writable_file(path: Path, what: str) -> Path:
    """A file to write: not a folder, a sane name, in a folder that exists (or whose
    parent does) and is writable."""
    path = Path(path)
    _check_name_lengths(path, what)  # first: looking at a too-long name is an OS error
    if path.is_dir():
        raise BadInput(f"{what} {path}: is a folder; give a file name")
    writable_dir(path.parent if str(path.parent) else Path("."), what, create_parents=False)
    return path


def _check_name_lengths(path: Path, what: str) -> None:
    limit = 255  # NAME_MAX of Linux, macOS and Windows file systems alike
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            raise BadInput(
                f"{what}: a name in {path} is {len(os.fsencode(part))} bytes long, more than "
                f"a file system allows ({limit}); use a shorter name"
            )
    if len(os.fsencode(str(path))) > 4000:
        raise BadInput(f"{what}: the path is longer than a file system allows; use a shorter one")


def _can_create_in(folder: Path) -> bool:
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder):  # O_TMPFILE on Linux: never has a name
            return True
    except OSError:
        return False


def database(db: str | None, *, writes: bool) -> str:
    """The resolved URL after the checks that need no connection (syntax, in-memory)."""
    from safecli.store.engine import StoreError, parse_url, resolve_url
    from safecli.store.urls import is_sqlite_memory, mask_url, sqlite_path

    if db is not None and not db.strip():
        raise BadInput("--db: empty value; give a URL such as sqlite:///results/safecli.db")
    url = resolve_url(db)
    try:
        parsed = parse_url(url)
    except StoreError as e:
        raise BadInput(f"--db: {e}") from None
    if writes and is_sqlite_memory(parsed):
        raise BadInput(
            f"--db: {mask_url(url)} is an in-memory SQLite database, which cannot hold results "
            "(each worker gets its own, gone at exit); give a file, e.g. sqlite:///results/x.db"
        )
    file = sqlite_path(parsed)
    if file:
        target = Path(file)
        if target.is_dir():
            raise BadInput(f"--db {mask_url(url)}: {target} is a folder, not a database file")
        if writes and not target.exists():
            from safecli.store.engine import DEFAULT_DB

            folder = target.parent
            while not folder.exists() and folder.parent != folder:
                folder = folder.parent
            if folder.exists() and not folder.is_dir():  # a file where a folder should be
                writable_dir(target.parent, "--db: the database's folder")
            if url != DEFAULT_DB and not target.parent.is_dir():  # a typo, not a new study
                raise BadInput(
                    f"--db {mask_url(url)}: the folder {target.parent} does not exist; create "
                    "it first (only the default results/ folder is made for you)"
                )
            writable_dir(target.parent, "--db: the database's folder")
    return url


# ---- experiments.toml -----------------------------------------------------------------------
def read_config(path: Path) -> dict[str, Any]:
    """Parse a config file that is a small, regular, UTF-8 TOML file of sane depth."""
    import tomllib

    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise BadInput(f"{path}: no such file") from None
    except OSError as e:
        raise BadInput(f"{path}: cannot read: {e.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise BadInput(f"{path}: is a folder, not a config file")
    if not stat.S_ISREG(st.st_mode):
        raise BadInput(f"{path}: not a regular file (a pipe, device or socket)")
    if st.st_size > MAX_CONFIG_BYTES:
        raise BadInput(f"{path}: {st.st_size} bytes; a config file is at most {MAX_CONFIG_BYTES}")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise BadInput(f"{path}: cannot read: {e.strerror}") from None
    nul = data.find(b"\0")
    if nul >= 0:
        raise BadInput(f"{path}: binary file (NUL byte at offset {nul})")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"{path}: not UTF-8 text (byte {e.start})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise BadInput(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise BadInput(f"{path}: nested more than {MAX_CONFIG_DEPTH} levels deep") from None
    depth = _depth(raw)
    if depth > MAX_CONFIG_DEPTH:
        raise BadInput(f"{path}: nested {depth} levels deep (at most {MAX_CONFIG_DEPTH})")
    return raw


def _depth(value: Any) -> int:
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    return 0


def finite(value: Any, where: str) -> None:
    """Every number in ``value`` (nested lists and tables too) is finite."""
    if isinstance(value, float) and not math.isfinite(value):
        raise BadInput(f"{where} must be a finite number, got {value}")
    if isinstance(value, dict):
        for k, v in value.items():
            finite(v, f"{where}.{k}")
    elif isinstance(value, list | tuple):
        for v in value:
            finite(v, where)


# ---- the shared check of every command that trains ---------------------------------------
@dataclass(frozen=True)
class TrainingInputs:
    envs: list[str]
    algos: list[str]
    thetas: list[float] | None
    seeds: int | None
    seed_values: list[int] | None
    jobs: int
    db_url: str


def check_training_inputs(
    *,
    envs: Sequence[str] | None,
    algos: Sequence[str] | None,
    thetas_: Sequence[float] | None,
    seeds: int | None,
    seed_list: Sequence[int] | None,
    jobs: int,
    db: str | None,
    env_option: str = "--env",
    algo_option: str = "--algo",
    theta_option: str = "--theta",
) -> TrainingInputs:
    """Everything a training command was given that can be checked without the config."""
    return TrainingInputs(
        envs=names(envs, env_option),
        algos=names(algos, algo_option),
        thetas=thetas(thetas_, theta_option),
        seeds=count(seeds, "--seeds", 1, MAX_SEEDS),
        seed_values=seed_values(seed_list),
        jobs=count(jobs, "--jobs", 1, MAX_JOBS),
        db_url=database(db, writes=True),
    )
