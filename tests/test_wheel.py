"""A wheel installs and runs anywhere: built from the checkout's files, installed into a
fresh virtual environment, run from an empty folder outside the checkout.

Offline and quick: the wheel is built without build isolation and installed with
``--no-deps``; the fresh environment sees this interpreter's installed dependencies
through a ``.pth`` file (a path there is not a site directory, so no editable safecli
install from it can shadow the wheel).
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from tests.conftest import REPO

pytestmark = pytest.mark.slow


def _checkout_files() -> list[str]:
    res = subprocess.run(
        ["git", "-C", str(REPO), "ls-files", "-co", "--exclude-standard"],
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        pytest.skip("not a git checkout")
    return [f for f in res.stdout.splitlines() if (REPO / f).is_file()]


def test_wheel_runs_quick_preset_from_an_empty_folder(tmp_path):
    src = tmp_path / "src"
    for f in _checkout_files():
        if f.startswith(("reports/", "benchmarks/", "tests/")):
            continue  # not part of the package; keeps the copy small
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, src / f)
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation"]
        + ["-w", str(wheels), str(src)],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("safecli-*.whl")

    venv = tmp_path / "venv"
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run([base, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps"]
        + ["--no-index", str(wheel)],
        capture_output=True,
        text=True,
    )
    assert install.returncode == 0, install.stderr
    purelib = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    deps = {sysconfig.get_paths()["purelib"], *site.getsitepackages()}
    Path(purelib, "zz_deps.pth").write_text("\n".join(sorted(deps)) + "\n")

    work = tmp_path / "empty"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SAFECLI_DB")}
    where = subprocess.run(
        [str(py), "-c", "import safecli; print(safecli.__file__)"],
        capture_output=True,
        text=True,
        cwd=work,
        env=env,
    )
    assert where.stdout.startswith(str(venv)), where.stdout + where.stderr
    run = subprocess.run(
        [str(venv / "bin" / "safecli"), "run", "--env", "continuum", "--algo", "dqn"]
        + ["--preset", "quick", "-q"],
        capture_output=True,
        text=True,
        cwd=work,
        env=env,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    assert (work / "results" / "safecli.db").exists()
    assert len(list((work / "results" / "safecli.results" / "policies").glob("*.pt"))) == 2
    report = subprocess.run(
        [str(venv / "bin" / "safecli"), "report", "table1"],
        capture_output=True,
        text=True,
        cwd=work,
        env=env,
    )
    assert report.returncode == 0, report.stderr
    assert "Continuum World" in report.stdout
    assert (work / "results" / "safecli.results" / "reports" / "table1.md").exists()
    # The migrations ship too: a database made at the baseline upgrades from the wheel.
    old = work / "old.db"
    shutil.copy(REPO / "reports" / "design" / "paper.db", old)
    upgrade = subprocess.run(
        [str(venv / "bin" / "safecli"), "db", "upgrade", "--db", f"sqlite:///{old}"],
        capture_output=True,
        text=True,
        cwd=work,
        env=env,
    )
    assert upgrade.returncode == 0, upgrade.stderr
