"""The Python API: train → metrics, same store as the CLI, errors raised not exited."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import safecli

SMALL = """
[defaults]
hidden = [16]
train_steps = 300
learning_starts = 50
checkpoint_every = 150
buffer_size = 500
target_update = 50
eval_episodes = 5
final_episodes = 20
seeds = 2
[presets.tiny]
"""


def test_train_then_metrics(tmp_path):
    db = tmp_path / "api.db"
    tiny_config = tmp_path / "experiments.toml"
    tiny_config.write_text(SMALL)
    runs = safecli.train("continuum", "dqn", seeds=[0, 1], preset="tiny", db=db, config=tiny_config)
    assert [(r.env, r.algo, r.seed, r.status, r.trained) for r in runs] == [
        ("continuum", "dqn", 0, "finished", True),
        ("continuum", "dqn", 1, "finished", True),
    ]
    again = safecli.train("continuum", "dqn", seeds=2, preset="tiny", db=db, config=tiny_config)
    assert [r.run_id for r in again] == [r.run_id for r in runs]
    assert not any(r.trained for r in again)  # finished runs are skipped, as on the CLI

    df = safecli.metrics(f"sqlite:///{db}")
    assert set(df["run_id"]) == {r.run_id for r in runs}
    assert set(df["phase"]) == {"rollout", "train", "final"}
    assert df["config"].iloc[0]["train"]["train_steps"] == 300
    final = safecli.metrics(db, phase="final", seed=1)
    assert len(final) == 1 and final["seed"].iloc[0] == 1
    assert final["goal"].iloc[0] + final["unsafe"].iloc[0] <= final["episodes"].iloc[0]

    policy = safecli.load_policy(runs[1].run_id, db)
    obs = np.zeros((3, 2), dtype=np.float32)
    actions, _ = policy(obs)
    assert actions.shape == (3,) and not policy.masked
    np.testing.assert_array_equal(actions, policy.q_values(obs).argmax(-1))
    with pytest.raises(FileNotFoundError):
        safecli.load_policy(10_000, db)


def test_bad_arguments_raise(tmp_path, tiny_config):
    with pytest.raises(ValueError, match="unknown algorithm"):
        safecli.train("continuum", "sac", db=tmp_path / "x.db", config=tiny_config)
    with pytest.raises(KeyError, match="unknown domain"):
        safecli.train("mars", "dqn", db=tmp_path / "x.db", config=tiny_config)
    with pytest.raises(ValueError, match="unknown filter"):
        safecli.metrics(tmp_path / "x.db", colour="red")
    assert not (tmp_path / "x.db").exists()  # nothing written for bad input


def test_import_keeps_the_callers_matplotlib_backend():
    code = (
        "import matplotlib; matplotlib.use('svg'); "
        "import safecli, safecli.api, safecli.report, safecli.report.plotting, "
        "safecli.report.fig_training, safecli.report.fig_continuum, safecli.domains.rendering; "
        "from safecli.domains.continuum import continuum_frame; import numpy as np; "
        "continuum_frame(np.zeros((0, 2))); print(matplotlib.get_backend())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "svg"


def test_dir_lists_the_lazy_api():
    assert {"train", "metrics", "load_policy", "RunInfo"} <= set(dir(safecli))


def test_load_policy_declares_its_return_type():
    import typing

    from safecli import api
    from safecli.runner.policies import Policy

    # api imports Policy only for type checkers (it would pull in torch): supply it here.
    hints = typing.get_type_hints(api.load_policy, {**vars(api), "Policy": Policy})
    assert hints["return"] is Policy


def test_package_ships_py_typed():
    from importlib.resources import files

    assert files("safecli").joinpath("py.typed").is_file()


def test_progress_in_jupyter_without_ipywidgets_prints_plain_text(monkeypatch):
    from rich.console import Console

    from safecli.runner.executor import without_widgets_if_missing

    monkeypatch.setitem(sys.modules, "ipywidgets", None)  # import fails
    console = without_widgets_if_missing(Console(force_jupyter=True))
    assert not console.is_jupyter and not console.is_terminal
