"""Joint-DQN's two readings of "with probability β": §5.2's whole-action-space candidates
(then ε-greedy on Q) and Algorithm 4's uniform action. The default keeps every cell's hash."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from tests.tiny_runs import tiny_trainer


def _trainer(tiny_config, beta_action: str):
    return tiny_trainer(
        tiny_config, "continuum", "joint-dqn", [0, 1], 0.9, knobs={"beta_action": beta_action}
    )


def test_uniform_reading_draws_every_action_where_beta_is_one(tiny_config):
    """At step 0 β = 1: the uniform reading ignores Q; with ε = 0 the candidate reading is
    greedy on Q, so it takes one action per state, whatever the draws."""
    counts = {}
    for reading in ("candidates", "uniform"):
        trainer = _trainer(tiny_config, reading)
        trainer._reset_rows(np.arange(trainer.n))
        obs = torch.from_numpy(trainer.observe()).unsqueeze(1)
        stage = trainer.stages()[0]
        picked = [trainer.act(stage, 0, obs, epsilon=0.0).actions for _ in range(200)]
        counts[reading] = [len(set(a[i] for a in picked)) for i in range(trainer.n)]
    assert counts["candidates"] == [1, 1]
    assert all(c == trainer.n_actions for c in counts["uniform"])


def test_the_default_reading_keeps_the_hash_and_the_other_changes_it():
    from safecli.config import default_config_path, expand_runs, load_experiments

    exp = load_experiments(default_config_path())
    (spec,) = expand_runs(exp, ["continuum"], ["joint-dqn"], "paper", [0.99])
    assert spec.algo_settings.beta_action == "candidates"
    other = dataclasses.replace(
        spec, algo_settings=dataclasses.replace(spec.algo_settings, beta_action="uniform")
    )
    assert other.config_hash != spec.config_hash


def test_an_unknown_reading_is_refused(cli, tiny_config, tmp_path):
    res = cli(
        "run", "--env", "continuum", "--algo", "joint-dqn", "--config", str(tiny_config),
        "--preset", "tiny", "--set", "algos.joint-dqn.beta_action=sometimes",
        "--db", f"sqlite:///{tmp_path / 'x.db'}", "--dry-run",
    )  # fmt: skip
    assert res.returncode == 2 and "beta_action" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
