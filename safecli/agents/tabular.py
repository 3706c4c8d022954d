"""Tabular Q-learning on Sub Hunt's safety MDP (the paper's Theorem 1).

The table ``P[s, a]`` estimates the probability of reaching a goal (a kill) before an
unsafe state. As Theorem 1 asks, it starts at 0 everywhere except 1 in the goal (KILL)
state, there are no intermediate rewards and no discount (γ_safe = 1), and the update is

    P(s, a) ← P(s, a) + α · (r_safe + (1 − terminal) · max_a' P(s', a') − P(s, a)).

The driver passes ``r_safe = 1, terminal = True`` on a kill and ``r_safe = 0,
terminal = True`` on an escape; passing ``r_safe = 0, terminal = False`` on a kill gives
the same target because the KILL row holds ones and is never updated.

Choices (the theorem only asks for Robbins–Monro step sizes and GLIE exploration):

- step size ``α = 1 / (1 + n(s, a))^ω`` with ``n(s, a)`` the number of earlier updates of
  the pair and ``ω ∈ (0.5, 1]``: Σα = ∞ and Σα² < ∞. The first update has α = 1.
- exploration ε-greedy with ``ε(s) = c / (c + N(s))``, ``N(s)`` the number of earlier
  updates from state ``s`` (Singh et al. 2000's GLIE schedule): every state visited
  infinitely often has every action tried infinitely often (Σε = ∞) and the policy
  becomes greedy (ε → 0). Greedy ties are broken uniformly at random, which matters at
  the start when the table is all zeros.
- a batch of transitions is applied as if in sequence: all targets read the table as it
  was before the batch, and repeated ``(s, a)`` pairs in one batch are applied one after
  the other, each with its own step size (so a duplicate is never lost).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from safecli.core.seeding import restore_rng_states, rng_states, training_generators
from safecli.domains.base import GOAL, TIMEOUT, UNSAFE, RowRNG
from safecli.domains.subhunt import SIZE, SubHuntSim, kill_index, n_states, state_index


class TabularSafetyQ:
    """Q-learning of ``P_safe`` over a finite state–action table."""

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        goal_index: int | np.ndarray,
        omega: float = 0.7,
        glie_c: float = 1000.0,
    ):
        if not 0.5 < omega <= 1.0:
            raise ValueError(f"omega must be in (0.5, 1], got {omega}")
        if glie_c <= 0:
            raise ValueError(f"glie_c must be positive, got {glie_c}")
        self.n_states, self.n_actions = int(n_states), int(n_actions)
        self.omega, self.glie_c = float(omega), float(glie_c)
        self.goal_index = np.atleast_1d(np.asarray(goal_index, dtype=np.int64))
        self.p = np.zeros((self.n_states, self.n_actions), dtype=np.float32)
        self.p[self.goal_index] = 1.0
        self.n_sa = np.zeros((self.n_states, self.n_actions), dtype=np.int32)
        self.n_s = np.zeros(self.n_states, dtype=np.int32)

    def epsilon(self, states_idx: np.ndarray) -> np.ndarray:
        """float[n]: the GLIE exploration rate ``c / (c + N(s))`` of each state."""
        return self.glie_c / (self.glie_c + self.n_s[states_idx])

    def greedy(self, states_idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """int[n]: an action maximising ``P[s]``, ties broken uniformly at random."""
        values = self.p[states_idx]
        is_max = values == values.max(axis=1, keepdims=True)
        return (rng.random(values.shape) * is_max).argmax(axis=1)

    def act(self, states_idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """int[n]: ε-greedy actions with the GLIE rate of each state."""
        states_idx = np.asarray(states_idx, dtype=np.int64)
        actions = self.greedy(states_idx, rng)
        explore = rng.random(len(states_idx)) < self.epsilon(states_idx)
        actions[explore] = rng.integers(0, self.n_actions, int(explore.sum()))
        return actions

    def update(
        self,
        s: np.ndarray,
        a: np.ndarray,
        s_next: np.ndarray,
        r_safe: np.ndarray,
        terminal: np.ndarray,
    ) -> None:
        """Apply a batch of transitions (see the module docstring for the rule)."""
        s = np.asarray(s, dtype=np.int64)
        a = np.asarray(a, dtype=np.int64)
        target = np.asarray(r_safe, dtype=np.float64) + np.where(
            terminal, 0.0, self.p[np.asarray(s_next, dtype=np.int64)].max(axis=1)
        )
        # Rank of each transition among those with the same (s, a): round r applies the
        # r-th occurrence of every pair, so no fancy assignment sees a pair twice.
        key = s * self.n_actions + a
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        first = np.r_[True, sorted_key[1:] != sorted_key[:-1]]
        pos = np.arange(len(key))
        rank = pos - np.maximum.accumulate(np.where(first, pos, 0))
        for r in range(int(rank.max(initial=-1)) + 1):
            sel = order[rank == r]
            ss, aa = s[sel], a[sel]
            alpha = (1.0 + self.n_sa[ss, aa]) ** -self.omega
            old = self.p[ss, aa]
            self.p[ss, aa] = old + alpha * (target[sel] - old)
            self.n_sa[ss, aa] += 1
        np.add.at(self.n_s, s, 1)

    def error_vs(
        self, exact_table: np.ndarray, visited_only: bool = True, min_visits: int = 1
    ) -> dict[str, Any]:
        """Absolute error against an exact ``P_safe`` table: over the pairs updated at least
        ``min_visits`` times (``visited_only``) or over the whole table. ``visited_pairs``
        always counts the pairs updated at least once."""
        diff = np.abs(self.p.astype(np.float64) - exact_table)
        everywhere = np.ones(diff.shape, dtype=bool)
        mask = self.n_sa >= max(min_visits, 1) if visited_only else everywhere
        n = int(mask.sum())
        return {
            "max_abs": float(diff[mask].max()) if n else 0.0,
            "mean_abs": float(diff[mask].mean()) if n else 0.0,
            "visited_pairs": int((self.n_sa > 0).sum()),
        }

    def state_dict(self) -> dict[str, np.ndarray]:
        """The learner's arrays (numpy only), for checkpoints."""
        return {
            "p": self.p.copy(),
            "n_sa": self.n_sa.copy(),
            "n_s": self.n_s.copy(),
            "goal_index": self.goal_index.copy(),
            "hyper": np.array([self.omega, self.glie_c]),
        }

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore what `state_dict` returned."""
        if state["p"].shape != self.p.shape:
            raise ValueError(f"table shape {state['p'].shape} != {self.p.shape}")
        self.p = np.array(state["p"], dtype=np.float32)
        self.n_sa = np.array(state["n_sa"], dtype=np.int32)
        self.n_s = np.array(state["n_s"], dtype=np.int32)
        self.goal_index = np.array(state["goal_index"], dtype=np.int64)
        self.omega, self.glie_c = (float(x) for x in state["hyper"])


class SubHuntGames:
    """One learner's ``n_envs`` Sub Hunt games stepped together: the loop both drivers share
    (`train_tabular_safety` for tests and benchmarks, the runner's `TabularSafetyTrainer`).

    Its generators are the run seed's training ones (`core.seeding`: the environment's and
    the exploration's). A step acts ε-greedily on every game, applies the transitions to
    the table (``r_safe = 1`` on a kill) and restarts finished games at once.
    """

    def __init__(self, agent: TabularSafetyQ, n_envs: int, seed: int, gamma: float, size=SIZE):
        gens = training_generators(seed)
        self.agent, self.size, self.gamma = agent, size, gamma
        self.env_gen, self.act_gen = gens.env, gens.act
        self.rng = RowRNG(self.env_gen, n_envs)
        self.sim = SubHuntSim(n_envs, None, size=size)
        self.returns = np.zeros(n_envs)  # discounted return of each running game
        self.lengths = np.zeros(n_envs, dtype=np.int64)

    def start(self) -> None:
        self.sim.reset(self.rng)

    def step(self) -> Finished:
        """One batched step of every game; the games that ended in it."""
        sim, agent = self.sim, self.agent
        s = state_index(sim.state, self.size)
        discount = self.gamma ** sim.state["t"]
        a = agent.act(s, self.act_gen)
        result = sim.step(a, self.rng)
        killed = result.outcome == GOAL
        agent.update(
            s, a, state_index(sim.state, self.size), killed.astype(np.float64), result.terminated
        )
        self.returns += discount * result.reward
        self.lengths += 1
        done = np.flatnonzero(result.done)
        ended = Finished(result.outcome[done], self.returns[done], self.lengths[done], killed[done])
        self.returns[done] = 0.0
        self.lengths[done] = 0
        if len(done):
            sim.reset(self.rng, done)
        return ended

    def state_dict(self) -> dict:
        """The games (not the table): simulator state, both generators, running returns."""
        return {
            "sim": self.sim.get_state(),
            "rngs": rng_states((self.env_gen, self.act_gen)),
            "returns": self.returns.copy(),
            "lengths": self.lengths.copy(),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.sim.set_state(sd["sim"])
        restore_rng_states((self.env_gen, self.act_gen), sd["rngs"])
        self.returns = np.array(sd["returns"], dtype=np.float64)
        self.lengths = np.array(sd["lengths"], dtype=np.int64)


@dataclass(frozen=True)
class Finished:
    """The games one step ended: outcome code, discounted return, length, killed or not."""

    outcomes: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    killed: np.ndarray


@dataclass
class _EpisodeLog:
    """Outcomes and returns of the episodes finished since the last checkpoint."""

    outcomes: list[int]
    returns: list[float]
    safety_returns: list[float]

    @classmethod
    def empty(cls) -> _EpisodeLog:
        return cls([], [], [])

    def add(self, ended: Finished) -> None:
        self.outcomes.extend(ended.outcomes.tolist())
        self.returns.extend(ended.returns.tolist())
        self.safety_returns.extend(ended.killed.astype(float).tolist())

    def info(self) -> dict[str, Any]:
        out = np.array(self.outcomes, dtype=np.int64)
        return {
            "episodes": len(out),
            "outcomes": {
                "goal": int((out == GOAL).sum()),
                "unsafe": int((out == UNSAFE).sum()),
                "timeout": int((out == TIMEOUT).sum()),
            },
            "returns": list(self.returns),
            "safety_returns": list(self.safety_returns),
            "mean_return": float(np.mean(self.returns)) if self.returns else None,
            "mean_safety_return": float(np.mean(self.safety_returns))
            if self.safety_returns
            else None,
        }


def train_tabular_safety(
    steps: int,
    seed: int = 0,
    n_envs: int = 256,
    checkpoint_every: int = 100_000,
    exact: np.ndarray | None = None,
    on_checkpoint: Callable[[int, dict[str, Any]], None] | None = None,
    size: int = SIZE,
    omega: float = 0.7,
    glie_c: float = 1000.0,
    gamma: float = 0.95,
    agent: TabularSafetyQ | None = None,
) -> TabularSafetyQ:
    """Train `TabularSafetyQ` on ``n_envs`` Sub Hunt games stepped together.

    ``steps`` and ``checkpoint_every`` count environment transitions (all rows together;
    rounded up to whole batch steps). Finished rows restart at once. At each checkpoint
    ``on_checkpoint(step, info)`` receives ``info`` with the outcome counts, the reward-MDP
    discounted returns (``gamma``) and safety returns (1 for a kill) of the episodes that
    ended since the last checkpoint, and, when ``exact`` (float[S, A]) is given, ``error``
    = `TabularSafetyQ.error_vs` over visited pairs. Returns the trained learner.
    """
    if agent is None:
        agent = TabularSafetyQ(n_states(size), 6, kill_index(size), omega=omega, glie_c=glie_c)
    games = SubHuntGames(agent, n_envs, seed, gamma, size=size)
    games.start()
    log = _EpisodeLog.empty()
    done_steps, next_checkpoint = 0, checkpoint_every
    while done_steps < steps:
        log.add(games.step())
        done_steps += n_envs
        if done_steps >= next_checkpoint or done_steps >= steps:
            if on_checkpoint is not None:
                info = log.info()
                info["step"] = done_steps
                if exact is not None:
                    info["error"] = agent.error_vs(exact)
                on_checkpoint(done_steps, info)
            log = _EpisodeLog.empty()
            while next_checkpoint <= done_steps:
                next_checkpoint += checkpoint_every
    return agent
