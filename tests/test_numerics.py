"""CPU-independent numbers: importing safecli puts MKL in its reproducible mode before
torch runs (unless the user chose a mode), and every run's provenance says which."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = (
    "import safecli, torch, json; from safecli import numerics; "
    "torch.randn(64, 64) @ torch.randn(64, 64); print(json.dumps(numerics.provenance()))"
)


def _probe(env_cbwr: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MKL_CBWR"}
    if env_cbwr is not None:
        env["MKL_CBWR"] = env_cbwr
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(out.stdout)


def test_importing_safecli_makes_mkl_take_its_compatible_path():
    got = _probe(None)
    if got["mkl_cbwr_effective"] is None:
        pytest.skip("this torch build exposes no MKL service functions")
    assert got["MKL_CBWR"] == "COMPATIBLE" and got["mkl_cbwr_effective"] == "COMPATIBLE"


def test_a_mode_the_user_set_wins():
    got = _probe("AUTO")
    if got["mkl_cbwr_effective"] is None:
        pytest.skip("this torch build exposes no MKL service functions")
    assert got["MKL_CBWR"] == "AUTO" and got["mkl_cbwr_effective"] == "AUTO"


def test_provenance_records_the_numerics_beside_the_versions():
    from safecli.core import provenance

    versions = provenance.collect()["versions"]
    for key in ("MKL_CBWR", "mkl_cbwr_effective", "mkl_cpu_branch", "torch_cpu_capability"):
        assert key in versions
    assert all(v is None or isinstance(v, str) for v in versions.values())  # flat, for html
