"""The committed reports are what their committed databases render, byte for byte, and
each index.html names the clean commit it was rendered at.

reports/paper/paper.db renders reports/paper/* (``safecli report all`` and the plan's
``safecli report confirmation``, the screen style), reports/design/paper.db (the earlier
5-seed reference of the design phase) renders reports/design/*, and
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
from safecli.report.confirmation import write_confirmation
from safecli.store.engine import make_engine
from tests.conftest import REPO

REPORTS = REPO / "reports"
GENERATED = re.compile(r"<p class='muted'>Generated .*?</p>")
# The commit that added a confirmation's plan, looked up in git when the report is made:
# absent from a checkout without history, so compared apart (see the last test).
PLAN_COMMIT = re.compile(r', committed in `[0-9a-f]+`|"plan_commit": (?:"[0-9a-f]+"|null)')


def _render(name: str, db, tmp_path, plan=None):
    copy = tmp_path / db.name
    shutil.copy(db, copy)
    kept = db.parent / f"{db.stem}.results" / "policies"
    if kept.is_dir():  # the kept policies travel with their database
        shutil.copytree(kept, tmp_path / f"{db.stem}.results" / "policies")
    out = tmp_path / "out"
    engine = make_engine(f"sqlite:///{copy}", create=False)
    try:
        with plotting.style("screen"):  # the CLI's default, as the committed files were made
            render(name, engine, out)
            if plan is not None:
                write_confirmation(engine, plan, out)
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
        if made.name.startswith("confirmation."):
            a, b = (PLAN_COMMIT.sub("", x.decode()).encode() for x in (a, b))
        if a != b:
            differ.append(str(ref.relative_to(REPO)))
    return differ


def test_paper_reports_re_render_byte_for_byte(tmp_path):
    paper = REPORTS / "paper"
    out = _render("all", paper / "paper.db", tmp_path, plan=paper / "plan.toml")
    assert not _differing(out, paper), _differing(out, paper)


def test_design_reports_re_render_byte_for_byte(tmp_path):
    design = REPORTS / "design"
    out = _render("all", design / "paper.db", tmp_path)
    assert not _differing(out, design), _differing(out, design)


def test_benchmark_report_re_renders_byte_for_byte(tmp_path):
    out = _render("benchmark", REPORTS / "benchmark" / "bench.db", tmp_path)
    assert not _differing(out, REPORTS / "benchmark"), _differing(out, REPORTS / "benchmark")


@pytest.mark.parametrize("folder", ["paper", "design"])
def test_index_names_the_clean_commit_it_was_rendered_at(folder):
    line = GENERATED.search((REPORTS / folder / "index.html").read_text()).group(0)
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


def test_the_confirmation_names_the_commit_that_added_its_plan():
    """The plan was committed before its seeds ran: the report says in which commit."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout: the commit cannot be looked up")
    shallow = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--is-shallow-repository"],
        capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    if shallow != "false":
        pytest.skip("a shallow checkout: the plan's first commit may not be in it")
    added = subprocess.run(
        ["git", "-C", str(REPO), "log", "--diff-filter=A", "--format=%H", "--",
         "reports/paper/plan.toml"],
        capture_output=True, text=True,
    ).stdout.split()  # fmt: skip
    if not added:
        pytest.skip("a shallow checkout: the plan's first commit is not in it")
    text = (REPORTS / "paper" / "confirmation.md").read_text()
    assert f"committed in `{added[-1][:12]}`" in text
