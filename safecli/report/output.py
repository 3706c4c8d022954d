"""Where and how ``safecli report`` writes: beside the database, atomically, and never
over a file git tracks unless ``--out`` names that folder.

Every report is rendered into a temporary folder beside the output folder first. A new
output folder is then that temporary folder renamed into place (one atomic step); into an
existing folder each file is moved with an atomic rename, ``index.html`` last. Either
way an interrupted ``report all`` leaves no truncated figure, and no index pointing at a
file that is not there in full.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from safecli.report import render


class TrackedFileError(ValueError):
    """The default output would overwrite files tracked by git."""


def _git(cwd: Path, *args: str) -> str | None:
    try:
        res = subprocess.run(
            ["git", "-C", str(cwd), *args], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return res.stdout if res.returncode == 0 else None


def git_tracked(paths: list[Path]) -> list[Path]:
    """The ``paths`` that git tracks (none where there is no git or no repository)."""
    existing = [p.resolve() for p in paths if p.exists()]
    if not existing:
        return []
    top = _git(existing[0].parent, "rev-parse", "--show-toplevel")
    if not top:
        return []
    root = Path(top.strip()).resolve()
    inside = [p for p in existing if p.is_relative_to(root)]
    listed = _git(root, "ls-files", "-z", "--", *(str(p.relative_to(root)) for p in inside))
    tracked = set((listed or "").split("\0")) - {""}
    return [p for p in inside if p.relative_to(root).as_posix() in tracked]


class Staged:
    """A temporary folder beside ``out`` to write into (`staged`); ``targets``: where its
    files went once moved into ``out``."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-", dir=self.out.parent))
        self.targets: list[Path] = []

    def files(self) -> tuple[list[Path], list[Path]]:
        """The files written so far (``index.html`` last: it points at the others) and the
        paths they will have in ``out``."""
        made = sorted(p for p in self.tmp.rglob("*") if p.is_file())
        made.sort(key=lambda p: p.name == "index.html")
        return made, [self.out / p.relative_to(self.tmp) for p in made]

    def commit(self) -> list[Path]:
        """Move everything into ``out``: a new folder in one rename, an existing one file by
        file (each an atomic rename), so no reader ever sees a truncated file."""
        made, self.targets = self.files()
        if not self.out.exists():
            self.tmp.rename(self.out)
        else:
            for src, dst in zip(made, self.targets, strict=True):
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
        return self.targets

    def discard(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def write_text_atomic(path: Path, text: str) -> Path:
    """One text file, written the way reports are: in full beside it, then renamed."""
    path = Path(path)
    stage = Staged(path)  # only its temporary folder: the one file is renamed by hand
    try:
        (stage.tmp / path.name).write_text(text, encoding="utf-8")
        path.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stage.tmp / path.name, path)
    finally:
        stage.discard()
    return path


def write_report(
    name: str,
    engine,
    out: Path,
    formats: list[str] | None,
    *,
    explicit: bool,
    deploy: str = "last",
    config: Path | None = None,
) -> tuple[str, list[Path]]:
    """Render report ``name`` into ``out``; return (text to print, files written)."""
    stage = Staged(out)
    try:
        text = render(name, engine, stage.tmp, formats, deploy, config)
        _, targets = stage.files()
        if not explicit:
            tracked = git_tracked(targets)
            if tracked:
                raise TrackedFileError(
                    f"would overwrite {len(tracked)} file(s) tracked by git in {out} "
                    f"(e.g. {tracked[0]}); pass --out {out} to write there on purpose"
                )
        targets = stage.commit()
    finally:
        stage.discard()
    return text.replace(str(stage.tmp), str(out)), targets
