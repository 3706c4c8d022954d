"""A seed-stacked Q-learner: online and target networks, Adam, the TD loss.

The same class learns the reward Q-function (``reward_key="rewards"``, Huber or squared
loss) and P_safe on the safety MDP (``reward_key="safe_rewards"``, sigmoid output,
γ_safe → 1):
the paper's point is that P_safe *is* a Q-function of a modified MDP.
"""

from __future__ import annotations

import torch

from safecli.agents import dueling as duel
from safecli.agents.networks import StackedMLP, clip_per_model_
from safecli.agents.optim import StackedAdam

# The TD losses: Huber (DQN's; quadratic within ±huber_delta, linear beyond), the squared
# error, and the cross-entropy of a sigmoid output (P_safe only).
LOSSES = ("huber", "mse", "cross-entropy")


class QLearner:
    def __init__(
        self,
        n: int,
        obs_dim: int,
        n_actions: int,
        hidden: tuple[int, ...],
        *,
        lr: float,
        init_seeds: list[int],
        reward_key: str = "rewards",
        sigmoid: bool = False,
        grad_clip: float = 10.0,
        loss: str = "huber",
        huber_delta: float = 1.0,
        double_q: bool = False,
        dueling: bool = False,
    ):
        if loss not in LOSSES or (loss == "cross-entropy" and not sigmoid):
            raise ValueError(
                f"loss {loss!r}: 'huber', 'mse', or 'cross-entropy' with a sigmoid output"
            )
        if not huber_delta > 0:
            raise ValueError(f"huber_delta must be > 0, got {huber_delta}")
        if dueling and sigmoid:
            raise ValueError("a dueling head has no sigmoid output")
        self.dueling, self.double_q = dueling, double_q
        out_dim = n_actions + 1 if dueling else n_actions  # dueling: [V, A_1 … A_n]
        self.online = StackedMLP(n, obs_dim, hidden, out_dim, seeds=init_seeds, sigmoid=sigmoid)
        self.target = self.online.twin()
        self.optimizer = StackedAdam(self.online.flat, lr=lr)
        self.reward_key = reward_key
        self.grad_clip = grad_clip
        self.loss = loss
        self.huber_delta = huber_delta
        self.last_td_error: torch.Tensor | None = None  # ``[N, B]`` of the latest gradient
        self._coef_key: tuple | None = None
        self._coef_value: torch.Tensor | None = None

    def values(self, obs: torch.Tensor, models: slice | None = None) -> torch.Tensor:
        """``obs[N, B, d] → [N, B, A]`` from the online network."""
        return self._q(self.online.forward(obs, models))  # .forward: no Module hooks to run

    def _q(self, out: torch.Tensor) -> torch.Tensor:
        return duel.combine(out) if self.dueling else out

    def bootstrap(self, next_obs: torch.Tensor, next_allowed: torch.Tensor | None):
        """``[N, B]``: the target network's value of the next state, over the allowed
        actions; with ``double_q`` at the online network's choice of action. A row with
        nothing allowed bootstraps 0."""
        next_q = self._q(self.target.forward(next_obs))
        chooser = self.values(next_obs) if self.double_q else next_q
        if next_allowed is not None:
            chooser = chooser.masked_fill(~next_allowed, float("-inf"))
        if self.double_q:
            best = next_q.gather(-1, chooser.argmax(-1, keepdim=True)).squeeze(-1)
        else:
            best = chooser.amax(-1)  # the max's value only (no argmax to compute)
        if next_allowed is not None:
            best = torch.where(next_allowed.any(-1), best, torch.zeros_like(best))
        return best

    def td_gradient(
        self,
        batch: dict[str, torch.Tensor],
        gamma: float,
        next_allowed: torch.Tensor | None = None,
        weight: float = 1.0,
        sample_weight: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``[N, P]``: the gradient w.r.t. ``online.flat`` of ``weight · Σ_seeds L_seed``, where
        ``L_seed`` is the mean Huber loss (threshold ``huber_delta``) of ``Q(s, a)`` against
        ``r + γ·max_a' Q_target(s', a')``; with ``loss="mse"`` the mean squared error; with
        ``loss="cross-entropy"`` the mean binary cross-entropy of the sigmoid output against
        that target, a probability for P_safe.

        Terminal transitions (goal/unsafe) do not bootstrap; time-limit cuts do.
        ``next_allowed`` restricts the target's max to the mask's allowed next actions.
        ``sample_weight[N, B]`` weights each sample's loss (prioritised replay's importance
        weights); the TD errors are left in ``last_td_error``.
        The gradient is computed by hand (see `StackedMLP.backward`): autograd's up to rounding.
        """
        out, inputs = self.online.forward_train(batch["obs"])
        q_all = self._q(out)
        actions = batch["actions"].unsqueeze(-1)
        q = q_all.gather(-1, actions).squeeze(-1)
        best = self.bootstrap(batch["next_obs"], next_allowed)
        y = batch[self.reward_key] + gamma * torch.rsub(batch["terminals"], 1.0) * best
        coef = self._coef(weight, q.shape[-1], q.dtype)  # the batch mean's 1/B
        self.last_td_error = td = q - y
        d_q = self._loss_slope(td).mul_(coef)
        if sample_weight is not None:
            d_q.mul_(sample_weight)
        d_q_all = torch.zeros_like(q_all).scatter_(-1, actions, d_q.unsqueeze(-1))
        d_out = duel.backward(d_q_all) if self.dueling else d_q_all
        return self.online.backward(inputs, d_out, d_logits=self.loss == "cross-entropy")

    def _loss_slope(self, td: torch.Tensor) -> torch.Tensor:
        """d ℓ / d q per sample, a new tensor (the caller scales it in place)."""
        if self.loss == "cross-entropy":
            return td.clone()  # d BCE(sigmoid(z), y) / dz = sigmoid(z) - y: never vanishing
        if self.loss == "mse":
            return td.mul(2.0)  # d (q - y)² / dq
        delta = self.huber_delta  # d Huber_δ(q - y) / dq = clamp(q - y, -δ, δ)
        return td.clamp(-delta, delta)

    def _coef(self, weight: float, batch: int, dtype: torch.dtype) -> torch.Tensor:
        """``weight / batch`` as a 0-d tensor, remade only when its inputs change: a new
        tensor every step costs two dispatches; the division is the same float32 one."""
        key = (weight, batch, dtype)
        if self._coef_key != key:
            self._coef_key, self._coef_value = key, torch.tensor(weight, dtype=dtype) / batch
        return self._coef_value

    def update(
        self,
        batch: dict[str, torch.Tensor],
        gamma: float,
        next_allowed: torch.Tensor | None = None,
        sample_weight: torch.Tensor | None = None,
    ) -> None:
        """One TD step for every seed: gradient, per-seed clipping, Adam."""
        self.apply(self.td_gradient(batch, gamma, next_allowed, sample_weight=sample_weight))

    def apply(self, grad: torch.Tensor) -> None:
        """Clip each seed's gradient (rows of ``grad``, in place), then one Adam step."""
        clip_per_model_(grad, self.grad_clip)
        self.optimizer.step(grad)

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    def state_dict(self) -> dict:
        return {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.online.load_state_dict(sd["online"])
        self.target.load_state_dict(sd["target"])
        self.optimizer.load_state_dict(sd["optimizer"])


def reference_td_gradient(learner: QLearner, batch, gamma, next_allowed, weight=1.0):
    """The TD loss written plainly and differentiated by autograd: the reference that
    `QLearner.td_gradient`'s hand-written backward pass is tested against
    (tests/test_learner_math.py). Training never calls it."""
    flat = learner.online.flat.detach().clone().requires_grad_(True)
    reference_td_loss(learner, flat, batch, gamma, next_allowed, weight).sum().backward()
    return flat.grad


def reference_td_loss(learner: QLearner, flat, batch, gamma, next_allowed, weight=1.0):
    """``loss[N]``, differentiable in ``flat`` (the online parameters, ``[N, P]``): each
    seed's TD loss, written plainly. Algorithms combine it into their own objective
    (Joint-DQN's eq. 6, `joint.reference_joint_gradient`).

    For seed ``i`` with online network ``f_i`` and target network ``f̄_i``::

        y      = r + γ (1 − done) · max_{a' ∈ A(s')} f̄_i(s', a')    (0 where A(s') = ∅)
        loss_i = weight · mean_batch ℓ(f_i(s, a), y)

    ``r`` is the reward (Q) or the safe reward 1[goal reached] (P_safe, with γ = γ_safe),
    ``A(s')`` every action or the masked set ``{a' : P_safe(s', a') ≥ θ}``, and ``ℓ`` the
    Huber loss with threshold δ (``huber_delta``), the squared error (``loss="mse"``), or
    the cross-entropy of the sigmoid output against ``y`` for P_safe.
    """
    net = learner.online
    x = batch["obs"]
    n = flat.shape[0]
    for k, ((fan_in, fan_out), (w0, b0)) in enumerate(zip(net.shapes, net.offsets, strict=True)):
        w = flat[:, w0 : w0 + fan_in * fan_out].view(n, fan_in, fan_out)
        b = flat[:, b0 : b0 + fan_out].view(n, 1, fan_out)
        x = torch.baddbmm(b, x, w)
        if k < len(net.shapes) - 1:
            x = torch.relu(x)
    logits = x.gather(-1, batch["actions"][..., None]).squeeze(-1)
    if net.sigmoid:
        x = torch.sigmoid(x)
    q = x.gather(-1, batch["actions"][..., None]).squeeze(-1)
    with torch.no_grad():
        next_q = learner.target(batch["next_obs"])
        if next_allowed is not None:
            next_q = next_q.masked_fill(~next_allowed, float("-inf"))
        best = next_q.max(-1).values
        best = torch.where(torch.isfinite(best), best, torch.zeros_like(best))
        y = batch[learner.reward_key] + gamma * (1.0 - batch["terminals"]) * best
    if learner.loss == "cross-entropy":
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        per_sample = bce(logits, y, reduction="none")
    elif learner.loss == "mse":
        per_sample = torch.nn.functional.mse_loss(q, y, reduction="none")
    else:
        per_sample = torch.nn.functional.huber_loss(
            q, y, reduction="none", delta=learner.huber_delta
        )
    return weight * per_sample.mean(-1)
