"""Ray scale-out: every node must see the driver's results folder, or the run stops."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from safecli.config import ConfigError
from safecli.runner.shared_results import MARKER_PREFIX, read_marker, verdict


def test_verdict_names_the_blind_nodes(tmp_path):
    verdict(tmp_path, {"10.0.0.1 (aa)": True})
    with pytest.raises(ConfigError, match=r"10\.0\.0\.2 \(bb\).*results folder.*SAFECLI_RESULTS"):
        verdict(tmp_path, {"10.0.0.1 (aa)": True, "10.0.0.2 (bb)": False})


def test_read_marker_on_a_machine_without_the_folder(tmp_path):
    assert read_marker(str(tmp_path / "absent" / "marker")) is None
    (tmp_path / "m").write_text("tok")
    assert read_marker(str(tmp_path / "m")) == "tok"


@pytest.mark.ray
def test_local_ray_sees_the_folder_and_leaves_no_marker(tmp_path):
    ray = pytest.importorskip("ray")
    from safecli.runner.shared_results import check_shared_results

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(
        address="local",
        num_cpus=1,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
    )
    try:
        cwd = Path.cwd()
        os.chdir(tmp_path)
        try:
            folder = check_shared_results(ray, "results")
        finally:
            os.chdir(cwd)
    finally:
        ray.shutdown()
    assert folder == (tmp_path / "results").resolve()
    assert not list(folder.glob(f"{MARKER_PREFIX}*"))
