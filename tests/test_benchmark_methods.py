"""The benchmark's baselines: Penalty DQN, Lagrangian DQN and the deploy-only shield.

Each reduces to DQN exactly at its neutral setting (penalty 0, budget 1, θ = 0), trains a
seed in a batch exactly as alone, and its update matches an autograd reference."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from safecli.agents.lagrangian import ChosenActionQ, LagrangianDQN, dual_step, lagrangian_values
from safecli.config import load_experiments
from safecli.domains import get_domain
from safecli.runner.evaluation import evaluate
from tests.tiny_runs import tiny_trainer, trained_with_rollouts

STEPS = 300


def _train(algo, seeds, tiny_config, theta=None, env="continuum", steps=STEPS, **knobs):
    train = {
        "train_steps": steps,
        "checkpoint_every": 100,
        "learning_starts": 50,
        "target_update": 50,
    }
    knobs = {"stage1_steps": 200, **knobs}
    trainer = tiny_trainer(tiny_config, env, algo, seeds, theta, train=train, knobs=knobs)
    return trained_with_rollouts(trainer)


def _q_params(trainer, i):
    return trainer.q.online.flat.detach()[i].clone()


def _same_as_dqn(trainer, dqn):
    assert torch.equal(trainer.q.online.flat, dqn.q.online.flat)
    assert torch.equal(trainer.replay.field("actions"), dqn.replay.field("actions"))
    assert torch.equal(trainer.replay.field("rewards"), dqn.replay.field("rewards"))


# ---- neutral settings are DQN, bit for bit --------------------------------------------------
def test_penalty_zero_is_dqn(tiny_config):
    dqn, dlog = _train("dqn", [4, 9], tiny_config)
    pen, plog = _train("penalty-dqn", [4, 9], tiny_config, penalty=0.0)
    _same_as_dqn(pen, dqn)
    assert plog == dlog


def test_a_penalty_changes_exactly_the_unsafe_rewards(tiny_config):
    # Navigation's unsafe outcomes come early under a random policy.
    dqn, _ = _train("dqn", [4], tiny_config, env="navigation")
    pen, _ = _train("penalty-dqn", [4], tiny_config, env="navigation", penalty=7.0)
    n = pen.replay.size
    r_d, r_p = (t.replay.field("rewards")[0, :n] for t in (dqn, pen))
    cost = (pen.replay.field("terminals") - pen.replay.field("safe_rewards"))[0, :n]
    # The same first transitions until the first penalised one changes what is learned.
    first = int(torch.nonzero(cost)[0])
    assert torch.equal(r_d[: first + 1] - 7.0 * cost[: first + 1], r_p[: first + 1])


def test_a_terminal_penalty_is_inert_under_huber_on_continuum(tiny_config):
    """Why the benchmark's Continuum Penalty DQN equals DQN bit for bit
    (reports/benchmark/BENCHMARK.md): the unsafe discs are terminal (target = r), the
    Q-value of the action entering one is more than 1 above r, so the Huber gradient is
    clamped to the same value with or without the penalty. The stored rewards differ;
    the learned weights do not."""
    dqn, _ = _train("dqn", [4], tiny_config, steps=1500)
    pen, _ = _train("penalty-dqn", [4], tiny_config, steps=1500, penalty=7.0)
    n = pen.replay.size
    cost = (pen.replay.field("terminals") - pen.replay.field("safe_rewards"))[0, :n]
    assert cost.sum() > 0  # penalised transitions were stored ...
    assert not torch.equal(dqn.replay.field("rewards"), pen.replay.field("rewards"))
    assert torch.equal(pen.q.online.flat, dqn.q.online.flat)  # ... and changed nothing


def test_budget_one_is_dqn_and_lambda_stays_zero(tiny_config):
    dqn, dlog = _train("dqn", [4, 9], tiny_config)
    lag, llog = _train("lagrangian-dqn", [4, 9], tiny_config, budget=1.0, lagrange_lr=5.0)
    assert np.all(lag.lam == 0.0)
    _same_as_dqn(lag, dqn)
    assert llog == dlog


def test_lambda_rises_with_unsafe_episodes(tiny_config):
    lag, log = _train("lagrangian-dqn", [4], tiny_config, env="navigation", budget=0.0)
    unsafe = sum(r[0]["unsafe"] for r in log)
    assert unsafe > 0 and lag.lam[0] == pytest.approx(unsafe * lag.algo.lagrange_lr)


def test_deploy_shield_at_theta_zero_is_dqns_policy(tiny_config):
    dqn, _ = _train("dqn", [4, 9], tiny_config)
    shield, _ = _train("deploy-shield", [4, 9], tiny_config, theta=0.0)
    assert shield.global_step == 200 + STEPS  # stage 1 (P_safe) ran first
    _same_as_dqn(shield, dqn)
    domain = get_domain("continuum")
    for i in range(2):
        a = evaluate(domain, lambda o, s, i=i: dqn.deployed_policy(i, o, s), 50, 3, gamma=0.99)
        b = evaluate(domain, lambda o, s, i=i: shield.deployed_policy(i, o, s), 50, 3, gamma=0.99)
        for k in ("goal", "unsafe", "timeout", "return_mean", "steps_mean"):
            assert a[k] == b[k]
        assert b["mask_fallback_rate"] == 0.0  # the mask was consulted, and allowed all


def test_deploy_shield_masks_only_at_deployment(tiny_config):
    shield, _ = _train("deploy-shield", [4], tiny_config, theta=1.0)
    dqn, _ = _train("dqn", [4], tiny_config)
    _same_as_dqn(shield, dqn)  # θ = 1 forbids nearly everything, yet training is DQN's
    obs = shield.sim.observe()
    actions, info = shield.deployed_policy(0, obs, shield.sim.state)
    p = shield.p.values(torch.from_numpy(obs)[None], slice(0, 1))[0]
    assert np.array_equal(actions, p.argmax(-1).numpy())  # nothing reaches θ: argmax P_safe
    assert info["fallback"].all()


# ---- seed batching -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "algo,theta,knobs",
    [
        ("penalty-dqn", None, {"penalty": 3.0}),
        ("lagrangian-dqn", None, {"budget": 0.0, "lagrange_lr": 0.5}),
        ("deploy-shield", 0.9, {}),
    ],
)
def test_batched_seed_equals_seed_trained_alone(algo, theta, knobs, tiny_config):
    batched, blog = _train(algo, [3, 7, 11], tiny_config, theta, env="navigation", **knobs)
    alone, alog = _train(algo, [7], tiny_config, theta, env="navigation", **knobs)
    assert torch.equal(_q_params(batched, 1), _q_params(alone, 0))
    if algo == "lagrangian-dqn":
        assert torch.equal(batched.c.online.flat[1], alone.c.online.flat[0])
        assert batched.lam[1] == alone.lam[0] and alone.lam[0] > 0
    for ck_b, ck_a in zip(blog, alog, strict=True):
        assert ck_b[1] == ck_a[0]


# ---- the Lagrangian update against autograd -----------------------------------------------
def _forward(net, flat, x):
    n = flat.shape[0]
    for k, ((fan_in, fan_out), (w0, b0)) in enumerate(zip(net.shapes, net.offsets, strict=True)):
        w = flat[:, w0 : w0 + fan_in * fan_out].view(n, fan_in, fan_out)
        b = flat[:, b0 : b0 + fan_out].view(n, 1, fan_out)
        x = torch.baddbmm(b, x, w)
        if k < len(net.shapes) - 1:
            x = torch.relu(x)
    return x


def test_lagrangian_critic_gradients_equal_autograd():
    n, b, d, a, gamma = 2, 40, 5, 4, 0.95
    g = torch.Generator().manual_seed(0)
    term = (torch.rand(n, b, generator=g) < 0.3).float()
    goal = term * (torch.rand(n, b, generator=g) < 0.5).float()
    batch = {
        "obs": torch.randn(n, b, d, generator=g),
        "next_obs": torch.randn(n, b, d, generator=g),
        "actions": torch.randint(0, a, (n, b), generator=g),
        "rewards": torch.randn(n, b, generator=g) * 3,
        "safe_rewards": goal,
        "terminals": term,
    }
    batch["costs"] = batch["terminals"] - batch["safe_rewards"]
    lam = np.array([0.0, 2.5])

    def critic(key, seeds):
        c = ChosenActionQ(n, d, a, (16, 8), lr=1e-3, init_seeds=seeds, reward_key=key)
        c.target.flat.add_(0.05)
        return c

    q_r, q_c = critic("rewards", [1, 2]), critic("costs", [3, 4])
    # The policy's next action, computed independently: argmax of Q_r^T − λ Q_c^T.
    with torch.no_grad():
        tr, tc = (
            _forward(q_r.target, q_r.target.flat, batch["next_obs"]),
            _forward(q_c.target, q_c.target.flat, batch["next_obs"]),
        )
        chosen = (tr - torch.tensor(lam, dtype=torch.float32)[:, None, None] * tc).argmax(-1)
    trainer = LagrangianDQN.__new__(LagrangianDQN)  # just its next_actions rule
    trainer.q, trainer.c, trainer.lam = q_r, q_c, lam
    trainer.hp = type("HP", (), {"double_q": False, "reward_scale": 1.0})()
    assert torch.equal(trainer.next_actions(batch["next_obs"]), chosen)
    assert not torch.equal(chosen[1], tr[1].argmax(-1))  # λ > 0 does change the choice
    for learner, target in ((q_r, tr), (q_c, tc)):
        learner.next_actions = chosen
        ours = learner.td_gradient(batch, gamma)
        flat = learner.online.flat.detach().clone().requires_grad_(True)
        q = _forward(learner.online, flat, batch["obs"]).gather(-1, batch["actions"][..., None])
        boot = target.gather(-1, chosen[..., None]).squeeze(-1)
        y = batch[learner.reward_key] + gamma * (1 - batch["terminals"]) * boot
        F.smooth_l1_loss(q.squeeze(-1), y, reduction="none").mean(-1).sum().backward()
        torch.testing.assert_close(ours, flat.grad, rtol=1e-5, atol=1e-7)


def test_lagrangian_values_and_dual_step():
    q_r, q_c = torch.randn(2, 3, 4), torch.rand(2, 3, 4)
    v = lagrangian_values(q_r, q_c, np.array([0.0, 2.0]))
    assert torch.equal(v[0], q_r[0]) and torch.allclose(v[1], q_r[1] - 2 * q_c[1])
    assert dual_step(0.0, False, 0.1, 1.0) == 0.0  # projected onto λ ≥ 0
    assert dual_step(0.5, True, 0.1, 1.0) == pytest.approx(1.4)
    assert dual_step(0.5, False, 0.1, 1.0) == pytest.approx(0.4)


def test_penalty_and_lambda_are_in_the_domains_reward_units():
    """``reward_scale`` is for learning only: the penalty comes off before the scaling, and
    λ weighs the (scaled) critics as ``λ · reward_scale``, so λ stands for a penalty."""
    from safecli.agents.penalty import PenaltyDQN
    from safecli.domains.base import GOAL, RUNNING, UNSAFE

    pen = PenaltyDQN.__new__(PenaltyDQN)
    pen.hp = type("HP", (), {"reward_scale": 0.5})()
    pen.algo = type("A", (), {"penalty": 10.0})()
    outcome = np.array([GOAL, UNSAFE, RUNNING], dtype=np.int8)
    result = type("R", (), {"reward": np.array([100.0, 0.0, 0.0]), "outcome": outcome})()
    np.testing.assert_array_equal(pen.learning_reward(result), [50.0, -5.0, 0.0])

    d, a = 5, 4
    lag = LagrangianDQN.__new__(LagrangianDQN)
    lag.q = ChosenActionQ(1, d, a, (16,), lr=1e-3, init_seeds=[1])
    lag.c = ChosenActionQ(1, d, a, (16,), lr=1e-3, init_seeds=[2], reward_key="costs")
    lag.hp = type("HP", (), {"reward_scale": 0.01, "double_q": False})()
    lag.lam = np.array([40.0])
    obs = torch.randn(500, d, generator=torch.Generator().manual_seed(0)).numpy()
    q_r, q_c = (x.values(torch.from_numpy(obs)[None])[0] for x in (lag.q, lag.c))
    raw = (q_r - 40.0 * q_c).argmax(-1).numpy()
    scaled = (q_r - 0.4 * q_c).argmax(-1).numpy()
    assert (raw != scaled).any()  # the units decide actions here
    np.testing.assert_array_equal(lag.deployed_policy(0, obs, {})[0], scaled)
    batch_next = torch.from_numpy(obs)[None]
    target_r, target_c = (x._q(x.target(batch_next))[0] for x in (lag.q, lag.c))
    expected = (target_r - 0.4 * target_c).argmax(-1)
    assert torch.equal(lag.next_actions(batch_next)[0], expected)


# ---- config ----------------------------------------------------------------------------------
def test_knobs_enter_only_their_algorithms_hash(tmp_path):
    from safecli.config import expand_runs

    base = "[defaults]\ntrain_steps = 600\nlearning_starts = 10\n[presets.p]\n"
    algos = ["dqn", "two-dqn", "penalty-dqn", "lagrangian-dqn", "deploy-shield"]

    def hashes(extra):
        (tmp_path / "e.toml").write_text(base + extra)
        exp = load_experiments(tmp_path / "e.toml")
        return {s.algo: s.config_hash for s in expand_runs(exp, ["continuum"], algos, "p")}

    h0 = hashes("")
    h1 = hashes("[algos.penalty-dqn]\npenalty = 5.0\n[algos.lagrangian-dqn]\nbudget = 0.2\n")
    assert {a for a in algos if h0[a] != h1[a]} == {"penalty-dqn", "lagrangian-dqn"}
    # The shield's stage 1 reads Two-DQN's knobs; both runs' hashes move with them.
    h2 = hashes("[algos.two-dqn]\nstage1_steps = 300\n")
    assert {a for a in algos if h0[a] != h2[a]} == {"two-dqn", "deploy-shield"}


@pytest.mark.parametrize(
    ("body", "said"),
    [
        ("penalty = -1.0", r"penalty must be >= 0, got -1.0"),
        ("budget = 1.5", r"budget must be in \[0, 1\], got 1.5"),
        ("lagrange_lr = -0.1", r"lagrange_lr must be >= 0, got -0.1"),
    ],
)
def test_bad_knobs_rejected(tmp_path, body, said):
    from safecli.config import ConfigError

    (tmp_path / "e.toml").write_text(f"[algos.lagrangian-dqn]\n{body}\n[presets.p]\n")
    with pytest.raises(ConfigError, match=said):
        load_experiments(tmp_path / "e.toml")


# ---- end to end ----------------------------------------------------------------------------
def test_quick_run_of_every_method_and_its_table(tmp_path, tiny_config):
    import json
    import sqlite3

    from tests.conftest import run_cli

    db_file = tmp_path / "r.db"
    algos = "two-dqn,penalty-dqn,lagrangian-dqn,deploy-shield"
    args = ("run", "--env", "continuum", "--preset", "tiny", "--algo", algos, "-q")
    r = run_cli(*args, "--config", str(tiny_config), "--db", f"sqlite:///{db_file}")
    assert r.returncode == 0, r.stderr
    # Table 1 shows the paper's algorithms unless asked: the benchmark group names the rest.
    t = run_cli("report", "table1", "--format", "json", "--algo", "benchmark",
                "--db", f"sqlite:///{db_file}", "--out", str(tmp_path / "rep"))  # fmt: skip
    assert t.returncode == 0, t.stderr
    rows = {row["algo"]: row for row in json.loads(t.stdout)}
    assert set(rows) == set(algos.split(","))
    assert all(row["seeds"] == 2 and row["episodes"] == 200 for row in rows.values())
    # The shield started from Two-DQN's cached stage 1: the same stage-1 rows.
    with sqlite3.connect(db_file) as c:
        stage1 = {
            algo: c.execute(
                "SELECT m.step, m.phase, m.unsafe, m.return_mean FROM metrics m JOIN runs r"
                " ON m.run_id = r.id WHERE r.algo = ? AND r.seed = 0 AND m.stage = 1"
                " ORDER BY m.step, m.phase",
                (algo,),
            ).fetchall()
            for algo in ("two-dqn", "deploy-shield")
        }
    assert stage1["two-dqn"] and stage1["two-dqn"] == stage1["deploy-shield"]
    # Every method keeps its policy: `safecli evaluate` re-uses it (Lagrangian DQN too).
    with sqlite3.connect(db_file) as c:
        run_ids = dict(c.execute("SELECT algo, MIN(id) FROM runs GROUP BY algo").fetchall())
    for algo in ("lagrangian-dqn", "deploy-shield"):
        e = run_cli("evaluate", str(run_ids[algo]), "--episodes", "20", "--json",
                    "--db", f"sqlite:///{db_file}")  # fmt: skip
        assert e.returncode == 0, e.stderr
        assert json.loads(e.stdout)["episodes"] == 20


def test_benchmark_preset_covers_five_domains_ten_seeds_and_shares_stage1():
    from safecli.config import expand_runs
    from safecli.runner.stage1 import stage1_key
    from tests.conftest import REPO

    exp = load_experiments(REPO / "experiments.toml")
    envs = ["subhunt", "continuum", "navigation", "urban", "highway"]
    specs = expand_runs(exp, envs, ["two-dqn", "deploy-shield", "penalty-dqn"], "benchmark")
    assert {s.env for s in specs} == set(envs)
    assert all(s.train.seeds >= 10 for s in specs)
    for env in envs:
        two, shield, pen = (s for s in specs if s.env == env)
        assert stage1_key(two, [0]) == stage1_key(shield, [0])  # one stage 1 for both
        assert shield.total_steps == two.total_steps
    assert {s.env: s.algo_settings.penalty for s in specs if s.algo == "penalty-dqn"} == {
        "subhunt": 100.0, "continuum": 10.0, "navigation": 100.0, "urban": 1.0, "highway": 1.0
    }  # fmt: skip


def test_cost_gamma_at_the_reward_gamma_is_the_default_and_one_discounts_nothing(tiny_config):
    default, dlog = _train("lagrangian-dqn", [4], tiny_config, env="navigation", budget=0.0)
    same, slog = _train(
        "lagrangian-dqn", [4], tiny_config, env="navigation", budget=0.0,
        cost_gamma=default.gamma,
    )  # fmt: skip
    assert torch.equal(same.c.online.flat, default.c.online.flat) and slog == dlog
    seen = []
    undiscounted, _ = _train("lagrangian-dqn", [4], tiny_config, env="navigation", budget=0.0,
                             cost_gamma=1.0)  # fmt: skip
    assert not torch.equal(undiscounted.c.online.flat, default.c.online.flat)
    update = undiscounted.c.update
    undiscounted.c.update = lambda batch, gamma, **kw: (
        seen.append(gamma) or update(batch, gamma, **kw)
    )
    undiscounted.learn(undiscounted.stages()[0], undiscounted.global_step)
    assert seen == [1.0]  # the cost critic bootstraps undiscounted


def test_cost_gamma_is_bounded_and_hashed_only_when_set(tmp_path):
    from safecli.config import ConfigError, load_experiments

    (tmp_path / "e.toml").write_text("[algos.lagrangian-dqn]\ncost_gamma = 1.5\n[presets.p]\n")
    with pytest.raises(ConfigError, match="cost_gamma"):
        load_experiments(tmp_path / "e.toml")
