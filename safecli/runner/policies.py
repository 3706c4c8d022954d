"""Kept policies: every finished run's deployed policy, small, on disk, loadable anywhere.

One file per run, ``<results>/policies/run-<RUN_ID>.pt``, written atomically when the run
finishes; a run that deploys its best checkpoint (``deploy_best``) also keeps that one,
``run-<RUN_ID>-best.pt``, in the same layout. It holds plain tensors, numbers and strings
only, so it loads with ``torch.load(weights_only=True)``:

- ``q``: the reward Q-network of that seed (its parameters, unpadded, and its layer sizes);
- ``p_safe``: the learned P_safe network of a masked algorithm that learns one (Two-DQN,
  Joint-DQN, the deploy shield), else None;
- ``cost``: Lagrangian DQN's cost critic ``Q_c`` and its final multiplier λ in the
  critics' reward units (its policy is greedy on ``Q_r − λ·Q_c``, not on Q_r), else absent;
- ``actor``: the PPO methods' policy network (its linear layers' weights and biases and
  the activation between them; ``q`` is then None), else absent;
- ``mask``: ``"network"`` (the P_safe above), ``"groundtruth"`` (VI-DQN and PPO + VI
  shield: the domain's value-iteration P_safe, recomputed from the model or its cache) or
  None (plain DQN, PPO);
- ``spec_json``: domain, algorithm, θ, seed, γ, domain options and the run's identity.

`load_policy` turns a file into a `Policy`: ``q_values(obs)``, ``p_safe(obs, state)``
and ``act(obs, theta)``, the paper's deployed rule — argmax of the action values (Q, or
Lagrangian DQN's ``Q_r − λ·Q_c``) over
``{a : P_safe(s, a) ≥ θ}``, or over ``{argmax_a P_safe}`` where that set is empty.
Tabular-safety keeps no file: its policy is a 1.28 M × 6 table (30 MB), not a network.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from safecli.agents import dueling as duel
from safecli.agents.exploration import greedy_allowed
from safecli.agents.lagrangian import lagrangian_values
from safecli.agents.mask_rules import RiskBudget, allowed_by_rule
from safecli.agents.networks import StackedMLP

FORMAT = 1  # bump when the file's layout changes


LAST, BEST = "last", "best"  # which of a run's networks a kept file holds
CHECKPOINTS = (LAST, BEST)


def policy_path(results_dir: str | Path, run_id: int, checkpoint: str = LAST) -> Path:
    """The kept file of a run's last iterate, or (``best``) of its best checkpoint."""
    if checkpoint not in CHECKPOINTS:
        raise ValueError(f"checkpoint must be one of {CHECKPOINTS}, got {checkpoint!r}")
    suffix = "" if checkpoint == LAST else "-best"
    return Path(results_dir) / "policies" / f"run-{int(run_id)}{suffix}.pt"


def _network(net: StackedMLP, index: int, dueling: bool = False) -> dict[str, Any]:
    """One seed of a stack: its parameters (unpadded) and what rebuilds the network
    (``dueling``: the output is ``[V, A_1 … A_n]``, combined into Q on loading)."""
    return {
        "flat": net.flat.detach()[index, : net.n_params].clone(),
        "in_dim": net.in_dim,
        "hidden": list(net.hidden),
        "out_dim": net.out_dim,
        "sigmoid": bool(net.sigmoid),
        "dueling": bool(dueling),
    }


def policy_state(
    trainer, seed_index: int, spec, run_id: int, seed: int, steps: int | None = None
) -> dict | None:
    """What `save` writes for seed ``seed_index`` of a trained seed-batched trainer
    (``steps``: the training step its networks are from, default the trainer's)."""
    actor = getattr(trainer, "kept_actor", None)  # the PPO methods: an actor, no Q
    if not hasattr(trainer, "q") and actor is None:
        return None  # tabular-safety: no network
    p = getattr(trainer, "p", None)
    mask = "network" if p is not None else ("groundtruth" if spec.algo == "vi-dqn" else None)
    if actor is not None:
        mask = trainer.kept_mask
    meta = {
        "run_id": int(run_id),
        "env": spec.env,
        "algo": spec.algo,
        "theta": spec.theta,
        "mask_rule": getattr(trainer.algo, "mask_rule", "absolute"),
        "seed": int(seed),
        "gamma": float(trainer.gamma),
        "options": spec.train.options,
        "config_hash": spec.config_hash,
        "steps": int(trainer.global_step if steps is None else steps),
    }
    state = {
        "format": FORMAT,
        "spec_json": json.dumps(meta, sort_keys=True),
        "q": None
        if actor is not None
        else _network(trainer.q.online, seed_index, trainer.q.dueling),
        "p_safe": None if p is None else _network(p.online, seed_index),
        "mask": mask,
    }
    if actor is not None:
        state["actor"] = actor(seed_index)
    c = getattr(trainer, "c", None)
    if c is not None:  # Lagrangian DQN: Q_r alone is not its policy
        lam_q = torch.tensor(float(trainer.lam_q()[seed_index]), dtype=torch.float64)
        state["cost"] = {"q": _network(c.online, seed_index, c.dueling), "lambda_q": lam_q}
    return state


def save(path: Path, state: dict) -> None:
    """Atomic: a temporary name, fsync, rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _rebuild(d: dict[str, Any]) -> StackedMLP:
    net = StackedMLP(
        1, int(d["in_dim"]), tuple(d["hidden"]), int(d["out_dim"]), seeds=[0], sigmoid=d["sigmoid"]
    )
    with torch.no_grad():
        net.flat.zero_()
        net.flat[0, : net.n_params] = d["flat"]
    net.dueling = bool(d.get("dueling", False))  # files kept before the switch: plain heads
    return net


def _q(net: StackedMLP, obs: torch.Tensor) -> torch.Tensor:
    out = net(obs)
    return duel.combine(out) if net.dueling else out


_ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}


def _rebuild_actor(d: dict[str, Any]) -> torch.nn.Sequential:
    """A PPO actor ``[1, B, obs] → [1, B, A]`` logits from its kept layers."""
    layers: list[torch.nn.Module] = []
    for k, (w, b) in enumerate(zip(d["weights"], d["biases"], strict=True)):
        linear = torch.nn.Linear(w.shape[1], w.shape[0])
        with torch.no_grad():
            linear.weight.copy_(w)
            linear.bias.copy_(b)
        layers.append(linear)
        if k < len(d["weights"]) - 1:
            layers.append(_ACTIVATIONS[d["activation"]]())
    return torch.nn.Sequential(*layers)


@dataclass
class Policy:
    """A kept policy. Observations are ``float[B, obs_dim]``; results are numpy arrays."""

    meta: dict[str, Any]
    q_net: StackedMLP | None  # None for the PPO methods (their ``actor``)
    p_net: StackedMLP | None
    mask: str | None
    groundtruth: Any = None  # VI-DQN: the solved model (``p_safe(state)``)
    cost_net: StackedMLP | None = None  # Lagrangian DQN: Q_c
    lam_q: float = 0.0  # Lagrangian DQN: its final λ in the critics' (scaled) reward units
    actor: torch.nn.Module | None = None  # the PPO methods: action logits, deployed greedily

    @property
    def theta(self) -> float | None:
        return self.meta["theta"]

    @property
    def masked(self) -> bool:
        return self.mask is not None

    @property
    def mask_rule(self) -> str:
        """The rule the run trained and was deployed with (files before it was kept:
        the paper's)."""
        return self.meta.get("mask_rule", "absolute")

    @staticmethod
    def _obs(obs) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))[None]

    @torch.no_grad()
    def q_values(self, obs) -> np.ndarray:
        """``float[B, A]``: the reward Q-values."""
        if self.q_net is None:
            raise ValueError(f"{self.meta['algo']} keeps a policy network, not Q-values")
        return _q(self.q_net, self._obs(obs))[0].numpy()

    @torch.no_grad()
    def action_values(self, obs) -> np.ndarray:
        """``float[B, A]``: what the deployed policy is greedy on — Q, or Lagrangian DQN's
        ``Q_r − λ·Q_c`` (computed as its trainer does, so the actions are the same), or a
        PPO actor's logits (its deterministic masked action is their allowed argmax)."""
        if self.actor is not None:
            return self.actor(self._obs(obs))[0].numpy()
        if self.cost_net is None:
            return self.q_values(obs)
        x = self._obs(obs)
        lam = np.array([self.lam_q])
        return lagrangian_values(_q(self.q_net, x), _q(self.cost_net, x), lam)[0].numpy()

    @torch.no_grad()
    def p_safe(self, obs, state: dict | None = None) -> np.ndarray:
        """``float[B, A]``: the P_safe the mask uses. VI-DQN's comes from the model and
        needs the simulator ``state`` of the rows (a `BatchedSim.state`)."""
        if self.mask == "network":
            return self.p_net(self._obs(obs))[0].numpy()
        if self.mask == "groundtruth":
            if state is None:
                raise ValueError("a value-iteration mask needs the simulator state of the rows")
            return np.asarray(self.groundtruth.p_safe(state), dtype=np.float64)
        raise ValueError(f"{self.meta['algo']} has no safety mask")

    def act(self, obs, theta: float | None = None, state: dict | None = None) -> np.ndarray:
        """``int[B]``: the deployed action (masked at ``theta``, default the run's θ)."""
        return self(obs, state, theta)[0]

    def __call__(self, obs, state: dict | None = None, theta: float | None = None):
        """``(actions int[B], info)`` — the signature `runner.evaluation.evaluate` takes,
        under the run's own (stateless) mask rule."""
        return self.deployment(theta)(obs, state)

    def deployment(self, theta: float | None = None, rule: str | None = None) -> Deployment:
        """This policy at ``theta`` under mask ``rule`` (default: the run's θ and rule;
        ``"budget"`` is stateful: `evaluate` tells it when episodes start and leave)."""
        return Deployment(self, self.theta if theta is None else float(theta), rule)


class Deployment:
    """A kept policy at one θ and mask rule, called as ``(obs, state) → (actions, info)``.

    ``begin(rows)`` starts a batch of episodes and ``keep(rows)`` drops the finished ones;
    only the risk-budget rule needs them (its budget is per episode)."""

    def __init__(self, policy: Policy, theta: float | None, rule: str | None = None):
        self.policy, self.theta = policy, theta
        self.rule = rule or policy.mask_rule
        self.budget: RiskBudget | None = None

    def begin(self, rows: int) -> None:
        if self.rule == "budget" and self.policy.masked:
            self.budget = RiskBudget(self.theta, rows)

    def keep(self, rows: np.ndarray) -> None:
        if self.budget is not None:
            self.budget.keep(rows)

    def __call__(self, obs, state: dict | None = None):
        values = torch.from_numpy(self.policy.action_values(obs))
        if not self.policy.masked:
            return greedy_allowed(values, None).numpy(), {}
        p = self.policy.p_safe(obs, state)
        if self.rule == "budget":
            if self.budget is None:  # called outside `evaluate`: one fresh episode per row
                self.begin(len(p))
            allowed, fallback = self.budget.allowed(p)
        else:
            allowed, fallback = allowed_by_rule(p, self.theta, self.rule)
        actions = greedy_allowed(values, torch.from_numpy(allowed)).numpy()
        if self.budget is not None:
            self.budget.spend(p, actions)
        return actions, {"fallback": fallback, "removed": p.shape[-1] - allowed.sum(-1)}


def load_policy(path: str | Path, *, results_dir: str | Path | None = None) -> Policy:
    """Load a kept policy file. ``results_dir``: where VI-DQN's ground truth is cached
    (default: the folder holding ``policies/``)."""
    path = Path(path)
    state = torch.load(path, weights_only=True)
    if state.get("format") != FORMAT:
        raise ValueError(f"{path}: policy file of another format ({state.get('format')})")
    policy = from_state(state)
    if policy.mask == "groundtruth":
        from safecli.groundtruth import load_or_solve

        policy.groundtruth = load_or_solve(policy.meta["env"], results_dir or path.parent.parent)
    return policy


def from_state(state: dict, groundtruth: Any = None) -> Policy:
    """The `Policy` of a `policy_state` dict (VI-DQN: pass its solved model)."""
    p_net = None if state["p_safe"] is None else _rebuild(state["p_safe"])
    meta = json.loads(state["spec_json"])
    q_net = None if state["q"] is None else _rebuild(state["q"])
    policy = Policy(meta, q_net, p_net, state["mask"], groundtruth)
    if state.get("actor") is not None:  # the PPO methods
        policy.actor = _rebuild_actor(state["actor"])
    if state.get("cost") is not None:  # Lagrangian DQN: greedy on Q_r − λ·Q_c
        policy.cost_net = _rebuild(state["cost"]["q"])
        policy.lam_q = float(state["cost"]["lambda_q"])
    return policy


def load_run_policy(run_id: int, db: str | None = None) -> Policy:
    """The kept policy of run ``run_id`` of the database ``db`` (default: ``SAFECLI_DB`` or
    the default store), found in that database's results folder."""
    from safecli.store.paths import results_dir_for

    results = results_dir_for(db)
    path = policy_path(results, run_id)
    if not path.exists():
        raise FileNotFoundError(f"run {run_id} kept no policy ({path} does not exist)")
    return load_policy(path, results_dir=results)
