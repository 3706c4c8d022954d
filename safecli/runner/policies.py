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
- ``spec_json``: domain, algorithm, θ, seed, γ, domain options and the run's identity;

Beside each file, ``run-<RUN_ID>.pt.json``, its manifest: whose file it is (run id,
algorithm, configuration hash) and the SHA-256 of the file's bytes. The policy file itself
is unchanged by it (same content and format as before manifests existed).

A kept file is not trusted blindly: loading it for a run (`load_policy` with ``expect``)
checks that it reads as a policy file, that its own record (``spec_json``) and its
manifest name that run, its algorithm and its configuration, and that its bytes match the
manifest's checksum. A 0-byte, truncated, random or altered file, or another run's file
copied over it, is a `PolicyFileError`: one line naming the file, and nothing is used.
Files kept before manifests existed still load: their ``spec_json`` identity is checked
the same way; only the checksum is missing, so damage inside the tensors can go unnoticed
there (torch's own zip reader still refuses a truncated or random file).
"""

from __future__ import annotations

import hashlib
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
from safecli.algorithms import get_algorithm
from safecli.core.layout import BEST, LAST, manifest_path, policy_path  # noqa: F401  (a kept file's names)

FORMAT = 1  # bump when the file's layout changes
IDENTITY = ("run_id", "algo", "config_hash")  # what a manifest names, checked against the run


class PolicyFileError(ValueError):
    """A kept policy file that is damaged, not a policy, or another run's; the message is
    one line naming the file."""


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
    from_model = get_algorithm(spec.algo).mask_source == "model"
    mask = "network" if p is not None else ("groundtruth" if from_model else None)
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


def file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save(path: Path, state: dict) -> None:
    """Atomic: a temporary name, fsync, rename; then its manifest, the same way. A crash
    between the two leaves a file without a manifest, which loads as an older one does."""
    from safecli.runner.checkpoints import torch_save, write_error

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    manifest = manifest_path(path)
    meta = json.loads(state["spec_json"])
    try:
        torch_save(state, tmp)
        record = {k: meta[k] for k in IDENTITY} | {"sha256": file_digest(tmp)}
        manifest.unlink(missing_ok=True)  # never a stale manifest beside a new file
        os.replace(tmp, path)
        tmp.write_text(json.dumps(record, sort_keys=True) + "\n")
        os.replace(tmp, manifest)
    except OSError as e:
        raise write_error(path, "kept policy", e) from None
    finally:
        tmp.unlink(missing_ok=True)


def remove(path: Path) -> list[Path]:
    """Delete a kept file and its manifest; return what was removed."""
    gone = []
    for p in (Path(path), manifest_path(path)):
        if p.exists():
            p.unlink()
            gone.append(p)
    return gone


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


def read_state(path: str | Path, expect: dict[str, Any] | None = None) -> dict:
    """The checked content of a kept policy file, or `PolicyFileError` naming it.

    ``expect``: what the file must belong to, any of ``run_id``, ``algo`` and
    ``config_hash`` (the run's row); a file that names another is refused."""
    path = Path(path)
    remedy = "remove the run (safecli runs rm) and train it again"
    try:
        if path.stat().st_size == 0:
            raise PolicyFileError(f"kept policy {path} is empty (0 bytes); {remedy}")
        state = torch.load(path, weights_only=True)  # never code from a file: tensors only
    except PolicyFileError:
        raise
    except OSError as e:
        raise PolicyFileError(f"kept policy {path} cannot be read: {e.strerror}") from None
    except Exception:  # noqa: BLE001 - torch's many ways of saying "not a file I wrote"
        raise PolicyFileError(
            f"kept policy {path} is damaged (truncated or not a policy file); {remedy}"
        ) from None
    fmt = state.get("format") if isinstance(state, dict) else None
    if fmt != FORMAT:
        what = "not a policy file" if fmt is None else f"written in another format ({fmt})"
        raise PolicyFileError(f"kept policy {path} is {what}; {remedy}")
    try:
        meta = json.loads(state["spec_json"])
        claimed = {k: meta[k] for k in IDENTITY}
    except (KeyError, TypeError, ValueError):
        raise PolicyFileError(f"kept policy {path} is not a policy file; {remedy}") from None
    if any(claimed.get(k) != v for k, v in (expect or {}).items()):
        raise PolicyFileError(
            f"kept policy {path} belongs to {_who(claimed, expect)}, not "
            f"{_who(expect, expect)} (copied or moved from another run); nothing was used"
        )
    _check_manifest(path, claimed, remedy)
    return state


def _check_manifest(path: Path, claimed: dict[str, Any], remedy: str) -> None:
    """The manifest beside ``path`` names what the file does and matches its bytes (no
    manifest: a file kept before they existed, checked on its own record alone)."""
    manifest = manifest_path(path)
    if not manifest.exists():
        return
    try:
        record = json.loads(manifest.read_text())
        named = {k: record[k] for k in IDENTITY}
        digest = record["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        raise PolicyFileError(f"kept policy manifest {manifest} is damaged; {remedy}") from None
    if named != claimed:
        raise PolicyFileError(
            f"kept policy {path} is {_who(claimed, IDENTITY)} but its manifest {manifest.name} "
            f"names {_who(named, IDENTITY)} (a file copied over another); {remedy}"
        )
    if file_digest(path) != digest:
        raise PolicyFileError(f"kept policy {path} is damaged (checksum mismatch); {remedy}")


def _who(identity: dict[str, Any], keys) -> str:
    """``run 3 (dqn, config 1a2b…)`` with the parts named in ``keys``."""
    parts = [str(identity[k]) for k in ("algo",) if k in keys]
    parts += [f"config {identity['config_hash']}" for k in ("config_hash",) if k in keys]
    run = f"run {identity['run_id']}" if "run_id" in keys else "a run"
    return run + (f" ({', '.join(parts)})" if parts else "")


def run_identity(run) -> dict[str, Any]:
    """What a kept file of ``run`` must name: a `Run` record or a runs-frame row."""
    run_id = run.id if hasattr(run, "id") else run.run_id
    return {"run_id": int(run_id), "algo": run.algo, "config_hash": run.config_hash}


def load_policy(
    path: str | Path,
    *,
    results_dir: str | Path | None = None,
    expect: dict[str, Any] | None = None,
) -> Policy:
    """Load a kept policy file, checked (`read_state`; ``expect``: the run it must belong
    to). ``results_dir``: where VI-DQN's ground truth is cached (default: the folder
    holding ``policies/``)."""
    path = Path(path)
    try:
        policy = from_state(read_state(path, expect))
    except PolicyFileError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError):
        raise PolicyFileError(f"kept policy {path}: its networks do not rebuild") from None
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
    return load_policy(path, results_dir=results, expect={"run_id": int(run_id)})
