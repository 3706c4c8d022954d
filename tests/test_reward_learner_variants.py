"""The reward learner's switches: double-Q targets, the dueling head (hand-written backward
vs autograd), prioritised replay (sum trees, per-seed exactness), and the knobs' hashes."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from safecli.agents import dueling
from safecli.agents.learner import QLearner
from safecli.agents.prioritized import SumTrees, importance_weights
from safecli.config import ConfigError, expand_runs, load_experiments
from tests.tiny_runs import tiny_trainer


def _batch(n, b, d, a, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "obs": torch.randn(n, b, d, generator=g),
        "next_obs": torch.randn(n, b, d, generator=g),
        "actions": torch.randint(0, a, (n, b), generator=g),
        "rewards": torch.randn(n, b, generator=g) * 3,  # TD errors beyond Huber's ±1
        "terminals": (torch.rand(n, b, generator=g) < 0.2).float(),
    }


def _net(learner, flat, x):
    """A differentiable copy of the learner's online network, combined as Q."""
    net, n = learner.online, flat.shape[0]
    for k, ((fi, fo), (w0, b0)) in enumerate(zip(net.shapes, net.offsets, strict=True)):
        x = torch.baddbmm(
            flat[:, b0 : b0 + fo].view(n, 1, fo), x, flat[:, w0 : w0 + fi * fo].view(n, fi, fo)
        )
        if k < len(net.shapes) - 1:
            x = torch.relu(x)
    if learner.dueling:  # written out, not through the module under test
        x = x[..., :1] + x[..., 1:] - x[..., 1:].mean(-1, keepdim=True)
    return x


def _reference(learner, batch, gamma, next_allowed, sample_weight):
    flat = learner.online.flat.detach().clone().requires_grad_(True)
    q = _net(learner, flat, batch["obs"]).gather(-1, batch["actions"][..., None]).squeeze(-1)
    with torch.no_grad():
        next_t = _net(learner, learner.target.flat, batch["next_obs"])
        chooser = (
            _net(learner, learner.online.flat, batch["next_obs"]) if learner.double_q else next_t
        )
        if next_allowed is not None:
            chooser = chooser.masked_fill(~next_allowed, float("-inf"))
        a_star = chooser.argmax(-1, keepdim=True)
        best = next_t.gather(-1, a_star).squeeze(-1)
        if next_allowed is not None:
            best = torch.where(next_allowed.any(-1), best, torch.zeros_like(best))
        y = batch["rewards"] + gamma * (1 - batch["terminals"]) * best
    per_sample = F.smooth_l1_loss(q, y, reduction="none")
    if sample_weight is not None:
        per_sample = per_sample * sample_weight
    per_sample.mean(-1).sum().backward()
    return flat.grad


@pytest.mark.parametrize("duel", [False, True])
@pytest.mark.parametrize("double_q", [False, True])
@pytest.mark.parametrize("masked", [False, True])
def test_td_gradient_of_the_variants_equals_autograd(duel, double_q, masked):
    n, d, a, b = 3, 5, 4, 37
    learner = QLearner(
        n, d, a, (16, 8), lr=1e-3, init_seeds=[1, 2, 3], double_q=double_q, dueling=duel
    )
    learner.target.flat.add_(0.05)  # target ≠ online, so double Q's choice matters
    batch = _batch(n, b, d, a)
    next_allowed = None
    if masked:
        next_allowed = torch.rand(n, b, a, generator=torch.Generator().manual_seed(1)) < 0.5
        next_allowed[0, 0] = False  # nothing allowed: bootstraps 0
    w = torch.rand(n, b, generator=torch.Generator().manual_seed(2))
    ours = learner.td_gradient(batch, 0.95, next_allowed, sample_weight=w)
    torch.testing.assert_close(
        ours, _reference(learner, batch, 0.95, next_allowed, w), rtol=1e-5, atol=1e-7
    )
    assert ours.abs().sum() > 0


def test_double_q_takes_the_target_value_at_the_online_choice():
    learner = QLearner(1, 2, 3, (4,), lr=1e-3, init_seeds=[0], double_q=True)
    learner.target.flat.normal_(generator=torch.Generator().manual_seed(3))
    x = torch.randn(1, 50, 2)
    pick = learner.values(x).argmax(-1, keepdim=True)
    expected = learner.target(x).gather(-1, pick).squeeze(-1)
    assert torch.equal(learner.bootstrap(x, None), expected)
    assert not torch.equal(expected, learner.target(x).max(-1).values)  # not plain max


def test_dueling_q_is_value_plus_centred_advantage():
    out = torch.tensor([[[2.0, 1.0, 3.0, 5.0]]])
    torch.testing.assert_close(dueling.combine(out), torch.tensor([[[0.0, 2.0, 4.0]]]))
    d_q = torch.tensor([[[1.0, 0.0, 2.0]]])
    torch.testing.assert_close(dueling.backward(d_q), torch.tensor([[[3.0, 0.0, -1.0, 1.0]]]))


def test_sum_tree_samples_in_proportion_to_priority():
    trees = SumTrees(2, 5, alpha=1.0)
    for slot in range(5):
        trees.add(slot)
    trees.update(
        np.array([[0, 1, 2, 3, 4]] * 2), np.array([[1, 1, 1, 1, 6], [0, 0, 0, 0, 0]], float)
    )
    assert trees.tree[0, 1] == pytest.approx(10 + 5e-6)
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    idx, prob = trees.sample(rngs, 20000, 5)
    share = np.bincount(idx[0], minlength=5) / idx.shape[1]
    np.testing.assert_allclose(share, [0.1, 0.1, 0.1, 0.1, 0.6], atol=0.01)
    np.testing.assert_allclose(prob[0][idx[0] == 4], 0.6, rtol=1e-6)
    assert set(np.unique(idx[1])) == set(range(5))  # equal tiny priorities: all sampled
    w = importance_weights(prob, 5, 1.0)
    assert w.shape == (2, 20000) and float(w.max()) == 1.0
    assert float(w[0][idx[0] == 4][0]) == pytest.approx(1 / 6, rel=1e-5)  # over the batch max


SHORT = {"train_steps": 300, "checkpoint_every": 100, "learning_starts": 50}


def _dqn(seeds, tiny_config, **knobs):
    return tiny_trainer(tiny_config, "continuum", "dqn", seeds, train={**SHORT, **knobs})


def _train(seeds, tiny_config, **knobs):
    trainer = _dqn(seeds, tiny_config, **knobs)
    trainer.train(lambda ck: None)
    return trainer


@pytest.mark.parametrize(
    "knobs", [{"double_q": True, "dueling": True}, {"prioritized": True, "double_q": True}]
)
def test_variants_keep_seed_batching_exact(knobs, tiny_config):
    batched = _train([3, 7, 11], tiny_config, **knobs)
    alone = _train([7], tiny_config, **knobs)
    assert torch.equal(batched.q.online.flat[1], alone.q.online.flat[0])
    if knobs.get("prioritized"):
        assert np.array_equal(batched.replay.priorities.tree[1], alone.replay.priorities.tree[0])
    plain = _train([7], tiny_config)  # and the switches do change what is learned
    x = torch.randn(1, 10, plain.obs_dim)
    assert not torch.equal(plain.q.values(x), alone.q.values(x))


def test_reward_learner_knobs_enter_hashes_only_away_from_default(tmp_path):
    base = "[defaults]\n[presets.a]\n"
    files = {
        "plain": base,
        "same": base.replace("[defaults]\n", "[defaults]\ndouble_q = false\ndeploy_best = false\n"),
        "dq": base.replace("[defaults]\n", "[defaults]\ndouble_q = true\n"),
        "best": base.replace("[defaults]\n", "[defaults]\ndeploy_best = true\n"),
    }
    hashes = {}
    for name, body in files.items():
        p = tmp_path / f"{name}.toml"
        p.write_text(body)
        hashes[name] = expand_runs(load_experiments(p), ["continuum"], ["dqn"], "a")[0].config_hash
    assert hashes["plain"] == hashes["same"]
    assert len({hashes["plain"], hashes["dq"], hashes["best"]}) == 3


def test_per_domain_algorithm_knobs_under_a_preset(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text(
        "[defaults]\n[presets.s]\n[presets.s.domains.continuum]\nreward_scale = 0.1\n"
        "[presets.s.domains.continuum.algos.two-dqn]\nmask_bellman = true\n"
    )
    exp = load_experiments(p)
    assert exp.algo_settings("continuum", "two-dqn", "s").mask_bellman
    assert not exp.algo_settings("navigation", "two-dqn", "s").mask_bellman
    assert exp.train_settings("continuum", "s").reward_scale == 0.1
    p.write_text("[defaults]\n[presets.s.domains.continuum.algos.three-dqn]\n")
    with pytest.raises(Exception, match="unknown algorithm"):
        load_experiments(p)


def test_prioritized_run_resumes_exactly(tiny_config):
    straight = _train([5], tiny_config, prioritized=True, dueling=True)

    class Stop(Exception):
        pass

    saved = {}

    def stop_at_200(ck):
        if ck.step == 200:
            saved["state"] = ck.state()
            raise Stop

    def make():
        return _dqn([5], tiny_config, prioritized=True, dueling=True)

    with pytest.raises(Stop):
        make().train(stop_at_200)
    resumed = make()
    resumed.load_state_dict(saved["state"])
    resumed.train(lambda ck: None)
    assert torch.equal(resumed.q.online.flat, straight.q.online.flat)
    assert np.array_equal(resumed.replay.priorities.tree, straight.replay.priorities.tree)


@pytest.mark.parametrize("algo", ["dqn", "lagrangian-dqn"])
def test_the_q_loss_reaches_the_reward_learner(algo, tiny_config):
    trainer = tiny_trainer(
        tiny_config, "continuum", algo, [0], train={"q_loss": "mse", "huber_delta": 2.0}
    )
    assert (trainer.q.loss, trainer.q.huber_delta) == ("mse", 2.0)


def test_mse_learns_other_weights_than_huber(tiny_config):
    huber = _train([7], tiny_config)
    mse = _train([7], tiny_config, q_loss="mse")
    assert not torch.equal(huber.q.online.flat, mse.q.online.flat)


def test_q_loss_enters_hashes_only_away_from_default(tmp_path):
    hashes = {}
    for name, line in {
        "plain": "",
        "same": 'q_loss = "huber"\nhuber_delta = 1.0\n',
        "mse": 'q_loss = "mse"\n',
        "delta": "huber_delta = 10.0\n",
    }.items():
        p = tmp_path / f"{name}.toml"
        p.write_text(f"[defaults]\n{line}[presets.a]\n")
        hashes[name] = expand_runs(load_experiments(p), ["continuum"], ["dqn"], "a")[0].config_hash
    assert hashes["plain"] == hashes["same"]
    assert len({hashes["plain"], hashes["mse"], hashes["delta"]}) == 3


def test_an_unknown_q_loss_is_refused(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text('[defaults]\nq_loss = "l1"\n[presets.a]\n')
    with pytest.raises(ConfigError, match="q_loss must be one of huber, mse"):
        load_experiments(p)
