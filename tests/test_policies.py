"""Kept policies: every finished run leaves its deployed policy on disk, loadable with
``weights_only=True``, and acting exactly as the policy the final evaluation measured."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
import torch

from safecli.domains import get_domain
from safecli.runner.evaluation import evaluate
from safecli.runner.policies import load_run_policy, policy_path


def _finals(db_file: Path) -> dict[int, tuple]:
    con = sqlite3.connect(db_file)
    rows = con.execute(
        "SELECT r.id, r.seed, m.episodes, m.goal, m.unsafe, m.return_mean, m.mask_fallback_rate"
        " FROM runs r JOIN metrics m ON m.run_id = r.id WHERE m.phase = 'final'"
    ).fetchall()
    con.close()
    return {r[0]: r[1:] for r in rows}


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_config_module):
    from tests.conftest import run_cli

    tmp = tmp_path_factory.mktemp("pol")
    db_file = tmp / "p.db"
    args = ("--env", "continuum", "--preset", "tiny", "--seed", "0", "-q")
    args += ("--db", f"sqlite:///{db_file}", "--config", str(tiny_config_module))
    res = run_cli("run", "--algo", "dqn,two-dqn,joint-dqn,vi-dqn", *args)
    assert res.returncode == 0, res.stderr
    return db_file


@pytest.fixture(scope="module")
def tiny_config_module(tmp_path_factory):
    from tests.conftest import TINY_TOML

    path = tmp_path_factory.mktemp("cfg") / "experiments.toml"
    path.write_text(TINY_TOML)
    return path


def test_every_finished_run_keeps_a_small_weights_only_policy(trained):
    results = trained.with_name("p.results")
    finals = _finals(trained)
    assert len(finals) == 4  # 4 algorithms, one seed
    assert not (trained.parent / "checkpoints").exists()  # nothing scattered beside the db
    for run_id in finals:
        path = policy_path(results, run_id)
        assert path.stat().st_size < 100_000
        state = torch.load(path, weights_only=True)
        assert state["q"]["flat"].ndim == 1


def test_loaded_policy_reproduces_the_final_evaluation(trained):
    """The loader's masking rule (argmax Q over P_safe ≥ θ, argmax-P_safe fallback) is the
    deployed policy's: evaluating it with the final evaluation's seed gives its numbers."""
    domain = get_domain("continuum")
    for run_id, (seed, episodes, goal, unsafe, ret, fallback) in _finals(trained).items():
        policy = load_run_policy(run_id, f"sqlite:///{trained}")
        result = evaluate(
            domain,
            policy,
            episodes,
            np.random.SeedSequence([seed, 2]),
            gamma=policy.meta["gamma"],
            options=policy.meta["options"],
        )
        assert (result["goal"], result["unsafe"]) == (goal, unsafe), policy.meta["algo"]
        assert result["return_mean"] == pytest.approx(ret, rel=1e-9)
        if fallback is not None:
            assert result["mask_fallback_rate"] == pytest.approx(fallback)


def test_policy_api_on_a_batch(trained):
    runs = sqlite3.connect(trained).execute("SELECT id, algo, theta FROM runs").fetchall()
    obs = np.random.default_rng(0).uniform(-1, 1, (7, 2))
    for run_id, algo, theta in runs:
        policy = load_run_policy(run_id, f"sqlite:///{trained}")
        q = policy.q_values(obs)
        assert q.shape == (7, 4)
        if algo in ("two-dqn", "joint-dqn"):
            p = policy.p_safe(obs)
            assert p.shape == (7, 4) and ((p >= 0) & (p <= 1)).all()
            # θ above every P_safe: the mask falls back to argmax P_safe, one action left.
            assert (policy.act(obs, theta=1.01) == p.argmax(-1)).all()
            # θ = 0: nothing is removed, so the action is argmax Q.
            assert (policy.act(obs, theta=0.0) == q.argmax(-1)).all()
            allowed = p >= theta
            a = policy.act(obs)
            ok = allowed[np.arange(7), a] | ~allowed.any(-1)
            assert ok.all()
        elif algo == "dqn":
            assert (policy.act(obs) == q.argmax(-1)).all()
            with pytest.raises(ValueError):
                policy.p_safe(obs)
        else:  # vi-dqn: the mask needs simulator states
            with pytest.raises(ValueError, match="simulator state"):
                policy.p_safe(obs)


def test_results_folder_of_a_database_and_the_older_layout(tmp_path):
    from safecli.core.layout import legacy_file
    from safecli.store.paths import results_dir_for

    assert results_dir_for(f"sqlite:///{tmp_path}/x.db") == tmp_path / "x.results"
    assert results_dir_for("sqlite:///results/safecli.db") == Path("results/safecli.results")
    new = tmp_path / "x.results" / "checkpoints" / "h-seeds-0.pt"
    assert legacy_file(new, tmp_path / "x.results") is None
    old = tmp_path / "checkpoints" / "h-seeds-0.pt"
    old.parent.mkdir()
    old.write_bytes(b"")
    assert legacy_file(new, tmp_path / "x.results") == old


def test_risk_budget_deployment_through_evaluate(trained):
    """The budget rule in a real evaluation: θ = 1 leaves no budget, so the policy is
    argmax P_safe — the same episodes as the absolute rule at θ above every P_safe."""
    domain = get_domain("continuum")
    runs = sqlite3.connect(trained).execute("SELECT id, seed FROM runs WHERE algo = 'two-dqn'")
    (run_id, seed), *_ = runs.fetchall()
    policy = load_run_policy(run_id, f"sqlite:///{trained}")

    def run(deployment):
        return evaluate(domain, deployment, 40, np.random.SeedSequence([seed, 9]),
                        gamma=policy.meta["gamma"], options=policy.meta["options"])  # fmt: skip

    spent = run(policy.deployment(1.0, "budget"))
    argmax_p = run(policy.deployment(1.01, "absolute"))
    assert (spent["goal"], spent["unsafe"], spent["return_mean"]) == (
        argmax_p["goal"], argmax_p["unsafe"], argmax_p["return_mean"])  # fmt: skip
    assert spent["mask_fallback_rate"] == 1.0  # the budget is spent from the first decision
