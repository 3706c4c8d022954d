"""Test episodes of a deployed policy, recorded decision by decision.

`record` runs the same batched evaluation as `safecli.runner.evaluation.evaluate` (one
shared generator, finished rows leave the batch) and keeps, for every decision, the
simulator state it was taken in, the mask's P_safe of every action, the action and
whether the fallback fired. With the runner's seed (``SeedSequence([seed, 2])``) and its
episode count the trace is the run's final evaluation, step for step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safecli.diagnostics.policy import PolicyView
from safecli.domains.base import UNSAFE, DomainSpec, RowRNG


@dataclass
class Trace:
    """One row per decision; ``state`` holds the simulator's arrays, one row per decision."""

    episode: np.ndarray  # int[D]
    t: np.ndarray  # int[D]: decisions already taken in this episode
    action: np.ndarray  # int[D]
    p_safe: np.ndarray | None  # float[D, A] (None for an unmasked policy)
    fallback: np.ndarray  # bool[D]
    state: dict[str, np.ndarray]
    outcome: np.ndarray  # int[E]: each episode's outcome code
    length: np.ndarray  # int[E]: decisions per episode
    max_steps: int | None

    @property
    def decisions(self) -> int:
        return len(self.episode)

    @property
    def before_end(self) -> np.ndarray:
        """int[D]: k = 1 for an episode's last decision, 2 for the one before, …"""
        return self.length[self.episode] - self.t

    @property
    def unsafe_episode(self) -> np.ndarray:
        """bool[D]: the decision belongs to an episode that ended unsafe."""
        return self.outcome[self.episode] == UNSAFE

    def rows(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """The simulator state of decisions ``idx`` (a state dict with len(idx) rows)."""
        return {k: v[idx] for k, v in self.state.items()}


def record(
    domain: DomainSpec,
    policy: PolicyView,
    episodes: int,
    seed: np.random.SeedSequence | int,
    *,
    options: dict | None = None,
) -> Trace:
    sim = domain.make_sim(episodes, evaluation=True, **(options or {}))
    rng = RowRNG(np.random.default_rng(seed), episodes)
    sim.reset(rng)
    live = np.arange(episodes)
    outcome = np.zeros(episodes, dtype=np.int64)
    length = np.zeros(episodes, dtype=np.int64)
    chunks: dict[str, list[np.ndarray]] = {k: [] for k in ("episode", "t", "action", "fb", "p")}
    states: list[dict[str, np.ndarray]] = []
    while len(live):
        obs = sim.observe()
        states.append(sim.get_state())
        p = policy.p_safe(obs, sim.state)
        actions, info = policy.act(obs, sim.state)
        chunks["episode"].append(live.copy())
        chunks["t"].append(length[live].copy())
        chunks["action"].append(np.asarray(actions, dtype=np.int64))
        chunks["fb"].append(np.asarray(info.get("fallback", np.zeros(len(live), bool)), bool))
        if p is not None:
            chunks["p"].append(p)
        result = sim.step(actions, rng)
        length[live] += 1
        done = result.done
        outcome[live[done]] = result.outcome[done]
        if done.any():
            keep = np.flatnonzero(~done)
            sim, rng, live = sim.take(keep), rng.take(keep), live[keep]
    state = {k: np.concatenate([s[k] for s in states]) for k in states[0]}
    return Trace(
        episode=np.concatenate(chunks["episode"]),
        t=np.concatenate(chunks["t"]),
        action=np.concatenate(chunks["action"]),
        p_safe=np.concatenate(chunks["p"]) if chunks["p"] else None,
        fallback=np.concatenate(chunks["fb"]),
        state=state,
        outcome=outcome,
        length=length,
        max_steps=domain.eval_max_steps,
    )
