"""The paper's safety mask for outside agents: a gymnasium wrapper with ``action_masks()``.

``action_masks()`` is the interface sb3-contrib's ``MaskablePPO`` (and its
``ActionMasker``-style code) looks for, so the wrapped env trains unchanged:

    env = SafetyMaskWrapper.from_value_iteration(gym.make("safecli/SubHunt-v0"), theta=0.99)
    MaskablePPO("MlpPolicy", env).learn(10_000)

The mask is ``{a : P_safe(s, a) ≥ θ}``, and ``{argmax_a P_safe(s, ·)}`` where that set is
empty (the paper's fallback, `safecli.core.masking.allowed_actions`), so at least one
action is always allowed. P_safe comes from the domain's value iteration (the VI-DQN mask,
read off the simulator's own state) or from a trained run's kept P_safe network
(``from_run``). ``info["mask_fallback"]`` says whether the mask of the new state fell back.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from safecli.agents.mask_wrapper import PSafeFn, PSafeMaskWrapper

__all__ = ["PSafeFn", "SafetyMaskWrapper", "domain_of"]


def domain_of(env: gym.Env) -> str:
    """The safecli domain name of a (wrapped) safecli env."""
    from safecli.domains.registry import DOMAINS

    sim = getattr(env.unwrapped, "sim", None)
    for name, spec in DOMAINS.items():
        module, _, cls = spec.sim_path.partition(":")
        if sim is not None and type(sim).__module__ == module and type(sim).__name__ == cls:
            return name
    raise ValueError(f"{env.unwrapped!r} is not a safecli environment")


class SafetyMaskWrapper(PSafeMaskWrapper):
    """`PSafeMaskWrapper` with P_safe's two sources: the domain's value iteration and a
    trained run's kept P_safe network."""

    # ---- sources ----------------------------------------------------------------------------
    @classmethod
    def from_value_iteration(
        cls, env: gym.Env, theta: float, cache_dir: str | Path | None = None, **params: Any
    ) -> SafetyMaskWrapper:
        """The domain's value-iteration P_safe (solved once, cached under ``cache_dir``;
        default: the default store's results folder, where ``safecli run`` caches it;
        ``params`` go to the solver, e.g. a coarser grid)."""
        from safecli.groundtruth import has_ground_truth, load_or_solve
        from safecli.store.paths import results_dir_for

        cache_dir = results_dir_for(None) if cache_dir is None else cache_dir

        name = domain_of(env)
        if not has_ground_truth(name):
            raise ValueError(f"domain {name!r} has no value-iteration model")
        solution = load_or_solve(name, cache_dir, **params)
        return cls(env, lambda obs, state: solution.p_safe(state)[0], theta)

    @classmethod
    def from_run(
        cls, env: gym.Env, run_id: int, db: str | None = None, theta: float | None = None
    ) -> SafetyMaskWrapper:
        """A trained masked run's P_safe (its kept policy), at ``theta`` (default: the run's)."""
        from safecli.api import load_policy

        policy = load_policy(run_id, db)
        if not policy.masked:
            raise ValueError(f"run {run_id} ({policy.meta['algo']}) has no safety mask")
        if policy.meta["env"] != domain_of(env):
            raise ValueError(f"run {run_id} was trained on {policy.meta['env']}, not this env")

        def p_safe(obs: np.ndarray, state: dict[str, np.ndarray]) -> np.ndarray:
            return policy.p_safe(obs[None], state)[0]

        return cls(env, p_safe, policy.theta if theta is None else theta)
