"""The P_safe switches: stage-1 behaviour, the "within the horizon" semantics,
double-Q targets, the relative mask rule, and per-domain algorithm knobs of a preset.

Each default must leave the paper preset's runs (and their hashes) as they were; each
non-default must do what it says, with the hand-written gradient still autograd's."""

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from safecli.agents.behaviour import most_progressive, stage1_actions
from safecli.agents.exploration import epsilon_greedy
from safecli.agents.mask_rules import allowed_by_rule
from safecli.agents.safety_learner import SafetyLearner, remaining_horizon, with_time
from safecli.algorithms import get_algorithm
from safecli.config import AlgoSettings, ConfigError, expand_runs, load_experiments
from safecli.domains import get_domain

from .conftest import TINY_TOML

SWITCHES = {
    "stage1_behaviour": "allowed-progress",
    "safety_horizon": "within",
    "safety_double_q": True,
    "mask_rule": "relative",
}


# ---- config ------------------------------------------------------------------------------
def test_paper_hashes_unchanged_by_the_new_knobs(paper_toml):
    # The reference database was made with this experiments.toml; its Urban cells' hashes
    # under today's run identity (sweep axes out of the hash; migration 0002 re-keys
    # reports/design/paper.db to these, tests/test_migrations.py checks every one of its runs).
    exp = load_experiments(paper_toml)
    specs = expand_runs(exp, ["urban"], ["dqn", "two-dqn", "joint-dqn"], "paper")
    hashes = {s.algo: s.config_hash for s in specs}
    assert hashes == {
        "dqn": "6ba0b84351661919",
        "two-dqn": "38d46b310e9ab67f",
        "joint-dqn": "9118b650f16f2290",
    }


@pytest.mark.parametrize("key,value", list(SWITCHES.items()) + [("stage1_theta", 0.9)])
def test_each_switch_enters_the_hash_only_away_from_its_default(tmp_path, key, value):
    base = tmp_path / "base.toml"
    base.write_text(TINY_TOML)
    other = tmp_path / "other.toml"
    literal = str(value).lower() if isinstance(value, bool) else repr(value).replace("'", '"')
    text = TINY_TOML.replace("[algos.two-dqn]\n", f"[algos.two-dqn]\n{key} = {literal}\n")
    other.write_text(text)
    (a,) = expand_runs(load_experiments(base), ["urban"], ["two-dqn"], "tiny")
    (b,) = expand_runs(load_experiments(other), ["urban"], ["two-dqn"], "tiny")
    assert key not in a.identity()["algo_settings"]
    assert b.identity()["algo_settings"][key] == value
    assert a.config_hash != b.config_hash


@pytest.mark.parametrize(
    "body,match",
    [
        ('stage1_behaviour = "fast"', "stage1_behaviour must be one of"),
        ('safety_horizon = "soon"', "safety_horizon must be one of"),
        ('mask_rule = "budget"', "mask_rule must be one of"),
        ("stage1_theta = 1.5", "stage1_theta"),
    ],
)
def test_bad_switch_values_rejected(tmp_path, body, match):
    path = tmp_path / "experiments.toml"
    path.write_text(TINY_TOML.replace("[algos.two-dqn]\n", f"[algos.two-dqn]\n{body}\n"))
    with pytest.raises(ConfigError, match=match):
        load_experiments(path)


def test_preset_can_set_algorithm_knobs_per_domain(tmp_path):
    path = tmp_path / "experiments.toml"
    path.write_text(
        TINY_TOML
        + "[presets.strong]\n[presets.strong.domains.urban]\ntrain_steps = 900\n"
        + '[presets.strong.domains.urban.algos.two-dqn]\nsafety_loss = "cross-entropy"\n'
    )
    exp = load_experiments(path)
    assert exp.train_settings("urban", "strong").train_steps == 900
    assert exp.algo_settings("urban", "two-dqn", "strong").safety_loss == "cross-entropy"
    assert exp.algo_settings("continuum", "two-dqn", "strong").safety_loss == "squared"
    assert exp.algo_settings("urban", "joint-dqn", "strong").safety_loss == "squared"
    path.write_text(TINY_TOML + "[presets.strong.domains.urban.algos.nope]\nlr = 1.0\n")
    with pytest.raises(ConfigError, match="unknown algorithm"):
        load_experiments(path)


# ---- stage-1 behaviour ---------------------------------------------------------------------
def test_greedy_p_is_the_papers_epsilon_greedy_on_p_safe():
    g = np.random.default_rng(0)
    p = torch.from_numpy(g.random((50, 4)))
    u = g.random((50, 2))
    ours = stage1_actions("greedy-p", p, 0.99, 0.3, u)
    assert np.array_equal(ours, epsilon_greedy(p, None, 0.3, u[:, 0], u[:, 1]))


def test_allowed_progress_drives_on_where_the_mask_allows_it():
    p = torch.tensor(
        [
            [1.0, 1.0, 1.0, 1.0],  # everything safe: full throttle (action 3)
            [1.0, 1.0, 0.999, 0.5],  # +2 and 0 below θ: the next most progressive, −2
            [0.2, 0.1, 0.3, 0.4],  # nothing reaches θ: the argmax fallback
        ],
        dtype=torch.float64,
    )
    u = np.array([[0.9, 0.0]] * 3)  # no exploration at ε = 0.5
    assert stage1_actions("allowed-progress", p, 0.9995, 0.5, u, (3, 2, 1, 0)).tolist() == [3, 1, 3]
    explore = np.array([[0.1, 0.3]] * 3)  # exploration: uniform over all actions
    assert stage1_actions("allowed-progress", p, 0.9995, 0.5, explore, (3, 2, 1, 0)).tolist() == [
        1,
        1,
        1,
    ]
    assert most_progressive(np.array([[True, False, True, False]]), (3, 2, 1, 0)).tolist() == [2]


def test_allowed_reward_follows_the_scout_within_the_mask_and_everywhere_without_one():
    p = torch.tensor(
        [
            [1.0, 1.0, 0.2, 1.0],  # the scout's best (2) is masked: its best allowed, 3
            [0.0, 0.0, 0.0, 0.0],  # no goal seen yet: the scout's best of all, 2
        ],
        dtype=torch.float64,
    )
    scout = torch.tensor([[0.0, 1.0, 9.0, 5.0]] * 2)
    u = np.array([[0.9, 0.0]] * 2)  # no exploration at ε = 0.5
    acts = stage1_actions("allowed-reward", p, 0.99, 0.5, u, scout_values=scout)
    assert acts.tolist() == [3, 2]


def test_allowed_reward_explores_among_every_action_not_only_the_allowed():
    g = np.random.default_rng(2)
    p = torch.tensor([[1.0, 0.2, 0.2, 0.2]]).repeat(400, 1)  # only action 0 allowed
    scout = torch.tensor([[0.0, 1.0, 9.0, 5.0]]).repeat(400, 1)
    acts = stage1_actions("allowed-reward", p, 0.99, 1.0, g.random((400, 2)), scout_values=scout)
    assert set(acts.tolist()) == {0, 1, 2, 3}  # the ε draw reaches the masked actions too
    greedy = stage1_actions("allowed-reward", p, 0.99, 0.0, g.random((400, 2)), scout_values=scout)
    assert set(greedy.tolist()) == {0}


def test_two_dqn_scout_learns_in_stage1_and_stage2_starts_fresh():
    tr = _urban_trainer("two-dqn", [0, 1], steps=160, stage1_behaviour="allowed-reward")
    fresh = _urban_trainer("two-dqn", [0, 1], steps=160)
    scout0 = tr.scout.online.flat.clone()
    stage1_end = {}

    def at_checkpoint(ck):
        if ck.step == tr.stages()[0].steps:
            stage1_end["q"] = tr.q.online.flat.clone()

    tr.train(at_checkpoint)
    assert not torch.equal(tr.scout.online.flat, scout0)  # the scout was trained
    assert torch.equal(stage1_end["q"], fresh.q.online.flat)  # Q untouched by stage 1
    assert "scout" in tr.learner_state()


def test_the_scout_makes_stage1_depend_on_the_reward_settings(tmp_path):
    from safecli.runner.stage1 import stage1_key

    def key(body: str) -> str:
        path = tmp_path / "e.toml"
        path.write_text(TINY_TOML.replace("[algos.two-dqn]\n", f"[algos.two-dqn]\n{body}\n"))
        (spec,) = expand_runs(load_experiments(path), ["navigation"], ["two-dqn"], "tiny")
        return stage1_key(spec, [0])

    scaled = TINY_TOML.replace("seeds = 2\n", "seeds = 2\nreward_scale = 0.01\n")
    path = tmp_path / "s.toml"
    for behaviour, shared in (("greedy-p", True), ("allowed-reward", False)):
        path.write_text(
            scaled.replace(
                "[algos.two-dqn]\n", f'[algos.two-dqn]\nstage1_behaviour = "{behaviour}"\n'
            )
        )
        (spec,) = expand_runs(load_experiments(path), ["navigation"], ["two-dqn"], "tiny")
        assert (stage1_key(spec, [0]) == key(f'stage1_behaviour = "{behaviour}"')) == shared


def test_allowed_uniform_keeps_to_the_allowed_actions():
    g = np.random.default_rng(1)
    p = torch.tensor([[1.0, 0.5, 1.0, 0.5]]).repeat(400, 1)
    acts = stage1_actions("allowed-uniform", p, 0.99, 0.0, g.random((400, 2)))
    assert set(acts.tolist()) == {0, 2}


def _urban_trainer(algo, seeds, steps=240, **knobs):
    torch.set_num_threads(1)
    from safecli.config import TrainSettings

    train = TrainSettings(
        hidden=(16,),
        train_steps=steps,
        learning_starts=40,
        checkpoint_every=120,
        buffer_size=500,
        target_update=60,
        eval_episodes=4,
        final_episodes=8,
    )
    algo_s = AlgoSettings(stage1_steps=steps, gamma_safe_fraction=0.5, **knobs)
    return get_algorithm(algo).trainer_cls(get_domain("urban"), train, algo_s, 0.9, seeds)


def test_two_dqn_stage1_acts_by_its_behaviour():
    # stage1_theta = 0 allows every action: allowed-progress at ε = 0 is full throttle,
    # greedy-p the argmax of the (untrained) P_safe.
    acts = {}
    for behaviour in ("greedy-p", "allowed-progress"):
        tr = _urban_trainer("two-dqn", list(range(8)), stage1_behaviour=behaviour, stage1_theta=0.0)
        tr._reset_rows(np.arange(tr.n))
        obs = torch.from_numpy(tr.observe())[:, None, :]
        acts[behaviour] = tr.act(tr.stages()[0], 0, obs, 0.0).actions
        p = tr.p.values(obs)[:, 0]
        if behaviour == "greedy-p":
            assert np.array_equal(acts[behaviour], p.argmax(-1).numpy())
    assert (acts["allowed-progress"] == 3).all()
    assert not (acts["greedy-p"] == 3).all()


def test_allowed_progress_needs_an_action_order():
    train = dataclasses.replace(_urban_trainer("two-dqn", [0]).hp, hidden=(8,))
    algo_s = AlgoSettings(stage1_behaviour="allowed-progress")
    with pytest.raises(ValueError, match="needs an action order"):
        get_algorithm("two-dqn").trainer_cls(get_domain("continuum"), train, algo_s, 0.9, [0])


# ---- seed batching stays exact with every switch on ----------------------------------------
@pytest.mark.parametrize(
    "algo,behaviour",
    [("two-dqn", "allowed-progress"), ("two-dqn", "allowed-reward"), ("joint-dqn", None)],
)
def test_seed_batching_exact_with_the_switches(algo, behaviour):
    knobs = dict(SWITCHES, safety_loss="cross-entropy", stage1_behaviour=behaviour)
    if algo == "joint-dqn":
        knobs.pop("stage1_behaviour")
    batched = _urban_trainer(algo, [3, 7, 11], steps=160, **knobs)
    alone = _urban_trainer(algo, [7], steps=160, **knobs)
    logs_b, logs_a = [], []
    batched.train(lambda ck: logs_b.append(ck.rollout[1]))
    alone.train(lambda ck: logs_a.append(ck.rollout[0]))
    for name in ("q", "p") + (("scout",) if behaviour == "allowed-reward" else ()):
        assert torch.equal(
            getattr(batched, name).online.flat[1], getattr(alone, name).online.flat[0]
        )
    assert logs_b == logs_a


# ---- "within the horizon": the time input and the cut as a failure -------------------------
def test_remaining_horizon():
    t = np.array([0, 50, 99, 100, 300, 399, 400])
    np.testing.assert_allclose(remaining_horizon(t[:4], 100, 100), [1.0, 0.5, 0.01, 0.0])
    # an evaluation with a 400-step limit sees a full training horizon until its last 100
    np.testing.assert_allclose(
        remaining_horizon(t, 400, 100), [1.0, 1.0, 1.0, 1.0, 1.0, 0.01, 0.0], rtol=1e-6
    )
    assert remaining_horizon(t, None, 100).tolist() == [1.0] * 7
    obs = np.zeros((7, 3), dtype=np.float32)
    assert with_time(obs, remaining_horizon(t, 400, 100)).shape == (7, 4)


def test_within_horizon_trainer_observes_the_time_left():
    tr = _urban_trainer("two-dqn", [0, 1], steps=150, safety_horizon="within")
    assert tr.obs_dim == tr.sim.obs_dim + 1
    tr.train(lambda ck: None)
    nxt = tr.replay.field("next_obs")[:, : tr.replay.size]
    cut = nxt[..., -1] == 0
    # 150 stage-2 steps from a fresh start: every row has had its 100-step cut or ended
    assert cut.any()
    assert (tr.replay.field("terminals")[:, : tr.replay.size][cut] == 0).all()
    # the deployed policy sees the evaluation's limit (400), i.e. a full horizon at t = 0
    state = {k: v.copy() for k, v in tr.sim.state.items()}
    state["t"] = np.zeros_like(state["t"])
    obs = tr.policy_obs(tr.sim.observe(), state)
    assert obs.shape[1] == tr.obs_dim and (obs[:, -1] == 1.0).all()


def test_eventually_keeps_the_simulators_observation():
    tr = _urban_trainer("two-dqn", [0])
    assert tr.obs_dim == tr.sim.obs_dim and not tr.time_input


# ---- the P_safe learner's options against autograd -----------------------------------------
def _batch(n, b, d, a, seed=0):
    g = torch.Generator().manual_seed(seed)
    next_obs = torch.randn(n, b, d, generator=g)
    next_obs[..., -1] = (torch.rand(n, b, generator=g) < 0.3).float() * 0.5  # 0: time up
    return {
        "obs": torch.randn(n, b, d, generator=g),
        "next_obs": next_obs,
        "actions": torch.randint(0, a, (n, b), generator=g),
        "rewards": torch.randn(n, b, generator=g),
        "safe_rewards": (torch.rand(n, b, generator=g) < 0.3).float(),
        "terminals": (torch.rand(n, b, generator=g) < 0.2).float(),
    }


def _reference(learner, batch, gamma, next_allowed):
    """Autograd through a copy of the online net, the target written out longhand."""
    net = learner.online
    flat = net.flat.detach().clone().requires_grad_(True)
    n, x = flat.shape[0], batch["obs"]
    for k, ((fan_in, fan_out), (w0, b0)) in enumerate(zip(net.shapes, net.offsets, strict=True)):
        w = flat[:, w0 : w0 + fan_in * fan_out].view(n, fan_in, fan_out)
        x = torch.baddbmm(flat[:, b0 : b0 + fan_out].view(n, 1, fan_out), x, w)
        if k < len(net.shapes) - 1:
            x = torch.relu(x)
    logits = x.gather(-1, batch["actions"][..., None]).squeeze(-1)
    with torch.no_grad():
        terminal = batch["terminals"].clone()
        if learner.within_horizon:
            terminal[batch["next_obs"][..., -1] == 0] = 1.0
        target_next = learner.target(batch["next_obs"])
        if learner.double_q:
            online_next = learner.online(batch["next_obs"])
            if next_allowed is not None:
                online_next = online_next.masked_fill(~next_allowed, -1.0)
            pick = online_next.argmax(-1, keepdim=True)
            best = target_next.gather(-1, pick).squeeze(-1)
        elif next_allowed is not None:
            best = target_next.masked_fill(~next_allowed, -1.0).max(-1).values
        else:
            best = target_next.max(-1).values
        y = batch["safe_rewards"] + gamma * (1.0 - terminal) * best
    if learner.loss == "cross-entropy":
        per = F.binary_cross_entropy_with_logits(logits, y, reduction="none")
    else:
        per = F.smooth_l1_loss(torch.sigmoid(logits), y, reduction="none")
    per.mean(-1).sum().backward()
    return flat.grad


@pytest.mark.parametrize("loss", ["huber", "cross-entropy"])
@pytest.mark.parametrize("double_q,within", [(True, False), (False, True), (True, True)])
@pytest.mark.parametrize("masked", [False, True])
def test_safety_learner_gradient_equals_autograd(loss, double_q, within, masked):
    n, d, a = 3, 5, 4
    learner = SafetyLearner(
        n,
        d,
        a,
        (16, 8),
        lr=1e-3,
        init_seeds=[1, 2, 3],
        reward_key="safe_rewards",
        sigmoid=True,
        loss=loss,
        double_q=double_q,
        within_horizon=within,
    )
    learner.target.flat.add_(0.05)
    batch = _batch(n, 48, d, a)
    next_allowed = None
    if masked:
        next_allowed = torch.rand(n, 48, a, generator=torch.Generator().manual_seed(2)) < 0.6
        next_allowed[..., 0] = True  # never empty, so the online argmax is defined
    ours = learner.td_gradient(batch, 1.0, next_allowed)
    ref = _reference(learner, batch, 1.0, next_allowed)
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-7)
    plain = SafetyLearner(
        n,
        d,
        a,
        (16, 8),
        lr=1e-3,
        init_seeds=[1, 2, 3],
        reward_key="safe_rewards",
        sigmoid=True,
        loss=loss,
    )
    plain.target.flat.copy_(learner.target.flat)
    assert not torch.allclose(plain.td_gradient(batch, 1.0, next_allowed), ours)


# ---- mask rules ------------------------------------------------------------------------------
def test_relative_rule_bounds_the_share_given_up():
    p = np.array([[1.0, 0.995, 0.98, 0.2], [0.5, 0.496, 0.3, 0.1], [0.2, 0.1, 0.05, 0.0]])
    allowed, fallback = allowed_by_rule(p, 0.99, "relative")
    assert allowed.tolist() == [
        [True, True, False, False],
        [True, True, False, False],
        [True, False, False, False],
    ]
    assert not fallback.any()
    absolute, fb = allowed_by_rule(p, 0.99, "absolute")
    assert absolute.tolist()[1] == [True, False, False, False] and fb.tolist() == [
        False,
        True,
        True,
    ]


def test_trainer_masks_by_its_rule():
    tr = _urban_trainer("two-dqn", [0], mask_rule="relative")
    tr._reset_rows(np.arange(tr.n))
    obs = torch.from_numpy(tr.observe())[:, None, :]
    p = tr.p.values(obs).numpy()
    allowed, _ = tr.mask(obs, tr.sim.state)
    assert np.array_equal(allowed, p >= 0.9 * p.max(-1, keepdims=True))
