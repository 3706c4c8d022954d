"""The hand-written learner pieces equal what PyTorch's own would compute: the TD
gradient (vs autograd on the Huber loss, up to float rounding: narrow layers use another
GEMM layout), the Adam step (vs torch.optim.Adam, bit for bit), and the packed replay
buffer (gives back exactly what was stored)."""

import numpy as np
import pytest
import torch

from safecli.agents.learner import QLearner, reference_td_gradient
from safecli.agents.networks import StackedMLP
from safecli.agents.optim import StackedAdam
from safecli.agents.replay import StackedReplay


def _batch(n, b, d, a, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "obs": torch.randn(n, b, d, generator=g),
        "next_obs": torch.randn(n, b, d, generator=g),
        "actions": torch.randint(0, a, (n, b), generator=g),
        "rewards": torch.randn(n, b, generator=g) * 3,  # some TD errors beyond Huber's ±1
        "safe_rewards": (torch.rand(n, b, generator=g) < 0.3).float(),
        "terminals": (torch.rand(n, b, generator=g) < 0.2).float(),
    }


@pytest.mark.parametrize(
    "sigmoid,loss", [(False, "huber"), (True, "huber"), (True, "cross-entropy")]
)
@pytest.mark.parametrize("masked", [False, True])
@pytest.mark.parametrize("batch_size", [64, 37])
def test_td_gradient_equals_autograd(sigmoid, loss, masked, batch_size):
    n, d, a = 3, 5, 4
    learner = QLearner(
        n,
        d,
        a,
        (16, 8),
        lr=1e-3,
        init_seeds=[1, 2, 3],
        reward_key="safe_rewards" if sigmoid else "rewards",
        sigmoid=sigmoid,
        loss=loss,
    )
    learner.target.flat.add_(0.05)  # target ≠ online, as between two syncs
    batch = _batch(n, batch_size, d, a)
    next_allowed = None
    if masked:
        g = torch.Generator().manual_seed(1)
        next_allowed = torch.rand(n, batch_size, a, generator=g) < 0.5
        next_allowed[0, 0] = False  # a row with nothing allowed bootstraps 0
    weight = 1.0
    ours = learner.td_gradient(batch, 0.97, next_allowed, weight=weight)
    ref = reference_td_gradient(learner, batch, 0.97, next_allowed, weight)
    assert ours.shape == learner.online.flat.shape
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-7)
    assert ours.abs().sum() > 0


@pytest.mark.parametrize(
    "loss,delta", [("huber", 1.0), ("huber", 0.3), ("huber", 2.5), ("mse", 1.0)]
)
@pytest.mark.parametrize("masked", [False, True])
def test_reward_loss_gradient_equals_autograd(loss, delta, masked):
    """The reward learner's Q losses (the Huber loss at any threshold δ, the squared
    error): the hand-written slope equals autograd's on F.huber_loss / F.mse_loss."""
    n, d, a = 3, 5, 4
    learner = QLearner(
        n, d, a, (16, 8), lr=1e-3, init_seeds=[1, 2, 3], loss=loss, huber_delta=delta
    )
    learner.target.flat.add_(0.05)
    batch = _batch(n, 64, d, a)  # rewards ~ 3·N(0, 1): errors on both sides of every δ
    next_allowed = None
    if masked:
        next_allowed = torch.rand(n, 64, a, generator=torch.Generator().manual_seed(1)) < 0.5
    ours = learner.td_gradient(batch, 0.97, next_allowed)
    ref = reference_td_gradient(learner, batch, 0.97, next_allowed)
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-7)
    td = learner.last_td_error.abs()
    assert (td > delta).any() and (td < delta).any()  # both branches of the Huber loss ran


def test_the_losses_differ_where_the_error_is_beyond_delta():
    batch = _batch(2, 32, 3, 2)
    grads = {
        (loss, delta): QLearner(
            2, 3, 2, (8,), lr=1e-3, init_seeds=[0, 1], loss=loss, huber_delta=delta
        ).td_gradient(batch, 0.9)
        for loss, delta in (("huber", 1.0), ("huber", 100.0), ("mse", 1.0))
    }
    # δ beyond every error: the Huber loss is half the squared error
    torch.testing.assert_close(grads["huber", 100.0] * 2, grads["mse", 1.0])
    assert not torch.allclose(grads["huber", 1.0], grads["huber", 100.0])


def test_huber_delta_must_be_positive():
    with pytest.raises(ValueError, match="huber_delta"):
        QLearner(1, 2, 2, (4,), lr=1e-3, init_seeds=[0], huber_delta=0.0)


def test_cross_entropy_needs_a_sigmoid_output():
    with pytest.raises(ValueError, match="cross-entropy"):
        QLearner(1, 2, 2, (4,), lr=1e-3, init_seeds=[0], loss="cross-entropy")


def test_td_gradient_is_linear_in_the_weight():
    learner = QLearner(2, 3, 2, (8,), lr=1e-3, init_seeds=[0, 1])
    batch = _batch(2, 16, 3, 2)
    g1 = learner.td_gradient(batch, 0.9)
    g3 = learner.td_gradient(batch, 0.9, weight=3.0)
    torch.testing.assert_close(g3, 3.0 * g1)


def test_stacked_adam_equals_torch_fused_adam():
    torch.manual_seed(0)
    start = torch.randn(2, 128)
    ours_p = start.clone()
    ours = StackedAdam(ours_p, lr=1e-3)
    ref_p = torch.nn.Parameter(start.clone())
    ref = torch.optim.Adam([ref_p], lr=1e-3, fused=True)
    for _ in range(5):
        grad = torch.randn(2, 128)
        ours.step(grad)
        ref_p.grad = grad.clone()
        ref.step()
    assert torch.equal(ours_p, ref_p.detach())
    # and its state survives a save/load round trip
    again = StackedAdam(ours_p.clone(), lr=1e-3)
    again.load_state_dict(ours.state_dict())
    grad = torch.randn(2, 128)
    p_before = ours_p.clone()
    ours.step(grad)
    again.step(grad)
    assert torch.equal(ours_p, again.param) and not torch.equal(ours_p, p_before)


def test_the_public_adam_fallback_is_torchs_single_tensor_adam():
    """Where torch lacks the private fused kernel, StackedAdam runs torch's own public
    formula: bit for bit ``torch.optim.Adam(foreach=False)``, and close to the fused one."""
    torch.manual_seed(1)
    start = torch.randn(3, 128)
    plain_p, fused_p = start.clone(), start.clone()
    plain, fused = StackedAdam(plain_p, lr=1e-3), StackedAdam(fused_p, lr=1e-3)
    plain.kernel = "plain"
    ref_p = torch.nn.Parameter(start.clone())
    ref = torch.optim.Adam([ref_p], lr=1e-3, foreach=False, fused=False)
    for _ in range(5):
        grad = torch.randn(3, 128)
        plain.step(grad)
        fused.step(grad)
        ref_p.grad = grad.clone()
        ref.step()
    assert torch.equal(plain_p, ref_p.detach())
    torch.testing.assert_close(plain_p, fused_p, rtol=1e-6, atol=1e-7)


def test_twin_has_its_own_parameters():
    net = StackedMLP(2, 3, (4,), 2, seeds=[0, 1])
    twin = net.twin()
    assert torch.equal(net.flat, twin.flat)
    net.flat.add_(1.0)
    assert not torch.equal(net.flat, twin.flat)
    x = torch.randn(2, 5, 3)
    # cached layer views follow the in-place update
    assert not torch.equal(net(x), twin(x))


def test_replay_gives_back_what_was_stored():
    n, d, a = 2, 3, 4
    replay = StackedReplay(n, 10, d, a, store_mask=True)
    rng = np.random.default_rng(0)
    stored = []
    for _ in range(4):
        t = {
            "obs": rng.normal(size=(n, d)).astype(np.float32),
            "actions": rng.integers(0, a, n),
            "rewards": rng.normal(size=n),
            "safe_rewards": rng.integers(0, 2, n).astype(np.float32),
            "terminals": rng.integers(0, 2, n).astype(bool),
            "next_obs": rng.normal(size=(n, d)).astype(np.float32),
            "next_allowed": rng.random((n, a)) < 0.5,
        }
        replay.add(
            t["obs"],
            t["actions"],
            t["rewards"],
            t["safe_rewards"],
            t["terminals"],
            t["next_obs"],
            t["next_allowed"],
        )
        stored.append(t)
    idx = torch.tensor([[3, 0, 2], [1, 1, 3]])
    batch = replay.gather(idx)
    for i in range(n):
        for j in range(3):
            t = stored[int(idx[i, j])]
            assert torch.equal(batch["obs"][i, j], torch.from_numpy(t["obs"][i]))
            assert torch.equal(batch["next_obs"][i, j], torch.from_numpy(t["next_obs"][i]))
            assert batch["actions"][i, j].item() == t["actions"][i]
            assert batch["actions"].dtype == torch.int64
            assert batch["rewards"][i, j].item() == np.float32(t["rewards"][i])
            assert batch["safe_rewards"][i, j].item() == t["safe_rewards"][i]
            assert batch["terminals"][i, j].item() == float(t["terminals"][i])
            assert torch.equal(batch["next_allowed"][i, j], torch.from_numpy(t["next_allowed"][i]))


def test_joint_dqn_learn_applies_the_autograd_gradient_of_eq_6():
    """What `JointDQN.learn` hands each network's Adam step is autograd's gradient of
    ``λ·L_P + L_Q`` (eq. 6) on the same minibatch, with a λ ≠ 1 so the weighting bites."""
    from safecli.agents.joint import JointDQN, reference_joint_gradient
    from safecli.config import AlgoSettings, TrainSettings
    from safecli.domains import get_domain

    torch.set_num_threads(1)
    train = TrainSettings(
        hidden=(16,),
        train_steps=60,
        learning_starts=30,
        checkpoint_every=60,
        buffer_size=200,
        batch_size=16,
        target_update=20,
        eval_episodes=2,
        final_episodes=2,
    )
    trainer = JointDQN(get_domain("continuum"), train, AlgoSettings(lambda_safe=0.3), 0.9, [0, 1])
    trainer.train(lambda ck: None)  # fills the replay and moves the targets off the online nets
    assert not (trainer.q.double_q or trainer.p.double_q or trainer.time_input)
    seen = {}
    for name, learner in (("q", trainer.q), ("p", trainer.p)):

        def spy(
            batch,
            gamma,
            next_allowed=None,
            weight=1.0,
            sample_weight=None,
            *,
            f=learner.td_gradient,
            n=name,
        ):
            seen[n] = (batch, gamma, next_allowed)
            return f(batch, gamma, next_allowed, weight, sample_weight)

        learner.td_gradient = spy
        learner.apply = lambda grad, n=name: seen.__setitem__(n + "_grad", grad.clone())
    stage = trainer.stages()[-1]
    trainer.learn(stage, trainer.global_step)
    (bq, gq, allowed_q), (bp, gp, _) = seen["q"], seen["p"]
    ref_q, ref_p = reference_joint_gradient(trainer, bq, gq, allowed_q, bp, gp)
    torch.testing.assert_close(seen["q_grad"], ref_q, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(seen["p_grad"], ref_p, rtol=1e-5, atol=1e-7)
    assert ref_p.abs().sum() > 0 and ref_q.abs().sum() > 0
