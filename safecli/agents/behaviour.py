"""Two-DQN stage 1's behaviour policy: which states the P_safe learner gets to see.

The paper says stage 1 acts "ε-greedily" and leaves open greedy with respect to what.
Greedy on P_safe itself (``"greedy-p"``, today's default) collapses on Urban Driving: once
γ_safe reaches 1, standing still for ever is a fixed point of the undiscounted safety MDP
(time-limit cuts are bootstrapped), every later episode is a timeout, and the states
where P_safe must discriminate are never visited again (docs/DESIGN_NOTES.md, Urban Driving).
The alternatives keep driving while still avoiding what the current mask forbids:

- ``"allowed-progress"``: the domain's most progressive action among those the current
  P_safe allows at ``stage1_theta`` (argmax fallback), ε-greedily over every action;
- ``"allowed-uniform"``: a uniform draw among the allowed actions, ε-greedily likewise;
- ``"allowed-reward"``: greedy on a *scout*, a reward Q-network that stage 1 trains on its
  own transitions and throws away at its end, among the allowed actions — and among every
  action where P_safe allows none, not its argmax: that is where no goal has been seen yet
  (Navigation's lap: P_safe is 0 everywhere, its argmax is noise, and greedy-p never
  completes one on 4 of 10 seeds), and the domain's reward is what leads to the goal.
  Stage 2 still starts its reward learner from scratch, so only the data stage 1 collects
  changes, not what stage 2 starts from.

The threshold is a fixed knob, not the run's θ, so one stage 1 still serves every θ.
"""

from __future__ import annotations

import numpy as np
import torch

from safecli.agents.exploration import epsilon_greedy, greedy_allowed
from safecli.core.masking import allowed_actions

# Actions in order of how far they take the agent towards its goal, per domain. Urban's
# actions are accelerations −4, −2, 0, +2 m/s²: driving on is what reaches the goal.
PROGRESS_ORDER: dict[str, tuple[int, ...]] = {
    "urban": (3, 2, 1, 0),
}


def needs_progress_order(behaviour: str) -> bool:
    return behaviour == "allowed-progress"


def needs_scout(behaviour: str) -> bool:
    return behaviour == "allowed-reward"


def progress_order(domain: str) -> tuple[int, ...]:
    if domain not in PROGRESS_ORDER:
        known = ", ".join(sorted(PROGRESS_ORDER))
        raise ValueError(
            f"stage1_behaviour 'allowed-progress' needs an action order; {domain} has none "
            f"(known: {known})"
        )
    return PROGRESS_ORDER[domain]


def most_progressive(allowed: np.ndarray, order: tuple[int, ...]) -> np.ndarray:
    """int[N]: per row, the first action of ``order`` that ``allowed[N, A]`` allows."""
    ranked = allowed[:, list(order)]  # at least one True per row (the argmax fallback)
    return np.asarray(order, dtype=np.int64)[ranked.argmax(-1)]


def stage1_actions(
    behaviour: str,
    p_values: torch.Tensor,
    theta: float,
    epsilon: float,
    u: np.ndarray,
    order: tuple[int, ...] | None = None,
    scout_values: torch.Tensor | None = None,
) -> np.ndarray:
    """Stage-1 actions ``int[N]`` from P_safe ``[N, A]`` and each row's two uniforms ``u``
    (``scout_values`` ``[N, A]``: the scout's Q, for ``"allowed-reward"`` only).

    With probability ε every kind draws uniformly among *all* actions (the collisions the
    learner must see); otherwise it picks as its name says.
    """
    if behaviour == "greedy-p":
        return epsilon_greedy(p_values, None, epsilon, u[:, 0], u[:, 1])
    if behaviour == "allowed-reward":
        safe = p_values.numpy() >= theta
        safe[~safe.any(-1)] = True  # nothing known to be safe yet: follow the reward
        chosen = greedy_allowed(scout_values, torch.from_numpy(safe)).numpy()
    elif behaviour == "allowed-uniform":
        allowed = torch.from_numpy(allowed_actions(p_values.numpy(), theta))
        chosen = epsilon_greedy(p_values, allowed, 1.0, np.zeros(len(u)), u[:, 1])
    elif behaviour == "allowed-progress":
        chosen = most_progressive(allowed_actions(p_values.numpy(), theta), order)
    else:
        raise ValueError(f"unknown stage-1 behaviour {behaviour!r}")
    # Exploring among every action, not only the allowed ones: the mask must also see what
    # it forbids, or its verdict on those actions is never corrected.
    random_any = epsilon_greedy(p_values, None, 1.0, np.zeros(len(u)), u[:, 1])
    return np.where(u[:, 0] < epsilon, random_any, chosen).astype(np.int64)
