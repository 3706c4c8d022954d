"""Numerics modes: `import safecli` leaves MKL alone; a process that trains applies the
mode asked for (fast by default, reproducible on request); every run records its mode,
a resume never mixes two, and `status` names a cell whose runs did."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys

import pytest

from safecli.core import numerics
from tests.conftest import REPO

GEMM = "torch.randn(64, 64) @ torch.randn(64, 64)"


def _probe(code: str, **env_vars: str) -> dict:
    """Run ``code`` (which prints JSON) in a fresh interpreter without MKL_CBWR set."""
    env = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", numerics.ENV_VAR)}
    env.update(env_vars, PYTHONPATH=str(REPO))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _needs_mkl(seen: dict) -> None:
    if seen["mkl_cbwr_effective"] is None:
        pytest.skip("this torch build exposes no MKL service functions")


def test_importing_safecli_changes_nothing_process_wide():
    got = _probe(
        "import os, json, safecli, safecli.api, torch; from safecli.core import numerics; "
        f"{GEMM}; print(json.dumps({{**numerics.provenance(), 'env': os.environ.get('MKL_CBWR')}}))"
    )
    _needs_mkl(got)
    assert got["env"] is None
    assert got["mkl_cbwr_effective"] == "OFF"  # MKL's own default, as without safecli
    assert got["numerics"] is None


@pytest.mark.parametrize(
    ("asked", "env_mode", "effective"),
    [
        (None, None, "AUTO"),
        ("reproducible", None, "COMPATIBLE"),
        (None, "reproducible", "COMPATIBLE"),
    ],
)
def test_apply_puts_mkl_in_the_mode_asked_for(asked, env_mode, effective):
    extra = {} if env_mode is None else {numerics.ENV_VAR: env_mode}
    got = _probe(
        "import json, torch; from safecli.core import numerics; "
        f"numerics.apply({asked!r}); {GEMM}; print(json.dumps(numerics.provenance()))",
        **extra,
    )
    _needs_mkl(got)
    assert got["mkl_cbwr_effective"] == effective
    assert got["MKL_CBWR"] == effective  # children of the process start in it too
    assert got["numerics"] == ("reproducible" if effective == "COMPATIBLE" else "fast")


FLUSH_PROBE = """
import json, torch
from safecli.core import numerics
numerics.apply({mode!r})
subnormal = lambda: bool((torch.full((8,), 1e-39) * 1.0 != 0).all())
with numerics.computing():
    inside = subnormal()
print(json.dumps({{"inside": inside, "after": subnormal(), **numerics.provenance()}}))
"""


@pytest.mark.parametrize(("mode", "flushed"), [("fast", True), ("reproducible", False)])
def test_fast_mode_flushes_subnormals_while_computing_only(mode, flushed):
    got = _probe(FLUSH_PROBE.format(mode=mode))
    assert got["inside"] is not flushed
    assert got["after"] is True  # the caller's own code keeps IEEE subnormals
    assert got["flush_denormal"] == str(flushed).lower()


REFUSAL_PROBE = f"""
import json, torch
from safecli.core import numerics
{GEMM}
try:
    numerics.apply("reproducible")
    print(json.dumps({{"raised": False}}))
except numerics.NumericsError as e:
    print(json.dumps({{"raised": True, "msg": str(e)}}))
"""


def test_reproducible_is_refused_once_mkl_ran_in_another_mode():
    got = _probe(REFUSAL_PROBE)
    if not got["raised"]:
        pytest.skip("this torch build exposes no MKL service functions")
    assert "MKL_CBWR=COMPATIBLE" in got["msg"]


def test_unknown_mode_is_bad_input():
    with pytest.raises(numerics.NumericsError, match="unknown numerics mode"):
        numerics.resolve("fastest")


@pytest.mark.parametrize("how", ["flag", "env"])
def test_cli_refuses_an_unknown_mode_in_one_line(tmp_path, how):
    db = tmp_path / "x.db"
    args = ["run", "--env", "continuum", "--algo", "dqn", "--db", f"sqlite:///{db}"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    if how == "flag":
        args += ["--numerics", "bogus"]
    else:
        env[numerics.ENV_VAR] = "bogus"
    res = subprocess.run(
        [sys.executable, "-m", "safecli.cli", *args], capture_output=True, text=True, env=env
    )
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "bogus" in res.stderr
    assert not db.exists()


def test_mode_of_reads_old_and_new_records():
    assert numerics.mode_of({"numerics": "fast"}) == "fast"
    assert numerics.mode_of({"mkl_cbwr_effective": "COMPATIBLE"}) == "reproducible"
    assert numerics.mode_of({"mkl_cbwr_effective": "AUTO,STRICT"}) == "fast"
    assert numerics.mode_of({"mkl_cbwr_effective": "OFF"}) == "mkl-default"
    assert numerics.mode_of({}) is None


def test_a_checkpoint_of_another_mode_is_not_resumed(tmp_path):
    other = "reproducible" if numerics.applied() == "fast" else "fast"
    with pytest.raises(numerics.NumericsError, match=f"--numerics {other}"):
        numerics.check_resume({"numerics": other}, tmp_path / "c.pt")
    numerics.check_resume({"numerics": numerics.applied()}, tmp_path / "c.pt")
    numerics.check_resume({}, tmp_path / "c.pt")  # saved before the modes: no record


def _tiny_run(cli, tiny_config, db, mode: str) -> None:
    res = cli(
        "run", "--env", "continuum", "--algo", "dqn", "--seed", "0", "--preset", "tiny",
        "--numerics", mode, "--config", str(tiny_config), "--db", f"sqlite:///{db}", "-q",
        "--set", "defaults.train_steps=200", "--set", "defaults.checkpoint_every=100",
        "--set", "defaults.final_episodes=4", "--set", "defaults.eval_episodes=2",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr


def test_every_run_records_its_mode_and_status_names_a_mixed_cell(cli, tiny_config, tmp_path):
    db = tmp_path / "m.db"
    _tiny_run(cli, tiny_config, db, "reproducible")
    with sqlite3.connect(db) as con:
        (versions,) = con.execute("select versions_json from runs").fetchone()
        # The same cell, as if a second machine had trained it in the other mode.
        con.execute(
            "insert into runs (config_hash, seed, env, algo, theta, preset, config_json, "
            "status, step, total_steps, created_at, versions_json) select config_hash, 1, env, "
            "algo, theta, preset, config_json, 'pending', 0, total_steps, created_at, ? "
            "from runs",
            (json.dumps({"numerics": "fast"}),),
        )
    recorded = json.loads(versions)
    assert recorded["numerics"] == "reproducible"
    if recorded["mkl_cbwr_effective"] is not None:
        assert recorded["mkl_cbwr_effective"] == "COMPATIBLE"
    res = cli("status", "--db", f"sqlite:///{db}")
    assert res.returncode == 0, res.stderr
    assert "mixed numerics: continuum/dqn" in res.stderr
    assert "fast (1 runs)" in res.stderr and "reproducible (1 runs)" in res.stderr
    listed = json.loads(cli("status", "--db", f"sqlite:///{db}", "--json").stdout)
    assert sorted(r["numerics"] for r in listed["runs"]) == ["fast", "reproducible"]
