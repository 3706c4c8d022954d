"""The committed reports are what their committed databases render, byte for byte, and
index.html names the clean commit they were rendered at.

reports/paper.db renders reports/* (``safecli report all``, the screen style) and
reports/benchmark/bench.db renders reports/benchmark/* (``safecli report benchmark``).
Only index.html's first line of text differs from one rendering to the next — it says
when, from which database file and at which commit the page was made — so that line is
compared apart: it must name a clean commit. The PNG and PDF files carry no creation date
(``plotting.METADATA``), so they compare byte for byte too. The databases are copied
first: a report's caches go beside its database, not into the repository.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from safecli.report import plotting, render
from safecli.store.engine import make_engine
from tests.conftest import REPO

REPORTS = REPO / "reports"
GENERATED = re.compile(r"<p class='muted'>Generated .*?</p>")


def _render(name: str, db, tmp_path):
    copy = tmp_path / db.name
    shutil.copy(db, copy)
    out = tmp_path / "out"
    engine = make_engine(f"sqlite:///{copy}", create=False)
    try:
        with plotting.style("screen"):  # the CLI's default, as the committed files were made
            render(name, engine, out)
    finally:
        engine.dispose()
    return out


def _differing(out, committed) -> list[str]:
    differ = []
    for made in sorted(p for p in out.rglob("*") if p.is_file()):
        ref = committed / made.relative_to(out)
        if not ref.is_file():
            differ.append(f"{ref.relative_to(REPO)} is not committed")
            continue
        a, b = made.read_bytes(), ref.read_bytes()
        if made.name == "index.html":
            a, b = (GENERATED.sub("", x.decode()).encode() for x in (a, b))
        if a != b:
            differ.append(str(ref.relative_to(REPO)))
    return differ


def test_paper_reports_re_render_byte_for_byte(tmp_path):
    out = _render("all", REPORTS / "paper.db", tmp_path)
    assert not _differing(out, REPORTS), _differing(out, REPORTS)


def test_benchmark_report_re_renders_byte_for_byte(tmp_path):
    out = _render("benchmark", REPORTS / "benchmark" / "bench.db", tmp_path)
    assert not _differing(out, REPORTS / "benchmark"), _differing(out, REPORTS / "benchmark")


def test_index_names_the_clean_commit_it_was_rendered_at():
    line = GENERATED.search((REPORTS / "index.html").read_text()).group(0)
    commit = re.search(r"at commit <code>([0-9a-f]{40})</code>", line)
    assert commit, line
    assert "(dirty)" not in line, line
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout: the commit cannot be looked up")
    found = subprocess.run(
        ["git", "-C", str(REPO), "cat-file", "-e", f"{commit.group(1)}^{{commit}}"],
        capture_output=True,
    )
    assert found.returncode == 0, f"commit {commit.group(1)} is not in this repository"
