"""Exact value iteration for Sub Hunt: the reward MDP (γ = 0.95) and the safety MDP.

The tabular MDP has ``8·size⁴ + 1`` states (1 280 001 for ``size = 20``) and 6 actions,
indexed by `safecli.domains.subhunt.state_index`. Two MDPs share its transitions:

- reward MDP: reward 100 on entering KILL, 0 otherwise, discount ``gamma``;
- safety MDP (the paper's M_safe): value 1 at KILL, 0 when the enemy escapes, no other
  reward, γ_safe = 1, so ``P_safe(s, a)`` is the maximal probability of a kill after
  taking ``a`` in ``s``.

How it is computed (vectorised, no per-state loop): the value array is viewed as a 6-D
grid ``[aware, goal, ty, tx, oy, ox]``. Because the enemy's move does not depend on our
action, one Bellman sweep first takes the expectation over the enemy's three moves
(clamped shifts of the ``tx``/``ty`` axes, per goal) and then applies each action as a
clamped shift of the ``ox``/``oy`` axes (moves), a copy from the ``aware = 1`` half
(PING), or a mix with the kill probability (ATTACK). Jacobi sweeps run until the values
stop changing; the enemy advances at least one cell per step, so that takes at most
``size`` sweeps and the result is the exact fixed point. The sweeps run in float64; the
stored tables are float32 (their rounding, < 1e-5, is far below the figures' precision).

Conventions where the spec is silent: terminal rows hold zeros, except KILL's row of the
safety table which holds ones (a goal state: the paper's initialisation of P_safe).
``share_below_099`` is the share of *reachable non-terminal* states whose best action has
``P_safe < 0.99``. `SubHuntModel.successors` is a second, explicit form of the same
transitions (next states and probabilities per state–action); it serves the
reachability count and the tests that check the sweeps and the simulator against it.
"""

from __future__ import annotations

import resource
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from safecli.domains.subhunt import (
    ATTACK,
    DIRS,
    ENEMY_MOVES,
    ENEMY_PROBS,
    KILL_RADIUS,
    KILL_REWARD,
    OWN_SPEED,
    P_AWARE_KILL,
    PING,
    SIZE,
    compose_index,
    decompose_index,
    kill_index,
    n_states,
    on_goal_edge,
    start_states,
    state_index,
)
from safecli.groundtruth import progress
from safecli.groundtruth.base import GroundTruth, cache_file, load_arrays, save_arrays

N_ACTIONS = 6
MODEL_VERSION = 1  # bump when the model or the solver changes, so old caches are ignored


@dataclass(frozen=True)
class SubHuntModel:
    """The parameters of one Sub Hunt MDP and its explicit transition function."""

    size: int = SIZE
    own_speed: int = OWN_SPEED
    kill_radius: float = KILL_RADIUS
    p_aware_kill: float = P_AWARE_KILL
    gamma: float = 0.95

    @property
    def n_states(self) -> int:
        return n_states(self.size)

    @property
    def kill_index(self) -> int:
        return kill_index(self.size)

    def params(self) -> dict[str, Any]:
        """What identifies the solution (the cache key)."""
        return {
            "size": self.size,
            "own_speed": self.own_speed,
            "kill_radius": self.kill_radius,
            "p_aware_kill": self.p_aware_kill,
            "gamma": self.gamma,
            "version": MODEL_VERSION,
        }

    def terminal(self, idx: np.ndarray) -> np.ndarray:
        """bool[k]: KILL, or the enemy on its goal edge."""
        idx = np.asarray(idx, dtype=np.int64)
        is_kill = idx == self.kill_index
        ox, oy, tx, ty, goal, aware = decompose_index(np.where(is_kill, 0, idx), self.size)
        return is_kill | on_goal_edge(np.stack([tx, ty], -1), goal, self.size)

    def successors(self, idx: np.ndarray, action: np.ndarray):
        """Explicit transitions of the state–action pairs ``(idx[k], action[k])``.

        Returns ``next_idx`` int64[k, 4], ``prob`` float[k, 4] and ``reward`` float[k, 4]:
        the three enemy moves (slots 0–2, probabilities 0.5/0.25/0.25 scaled by the chance
        of no kill; slots may repeat a state after clamping) and KILL (slot 3). Terminal
        states map to themselves with probability 1 and reward 0.
        """
        idx = np.asarray(idx, dtype=np.int64)
        action = np.broadcast_to(np.asarray(action, dtype=np.int64), idx.shape)
        term = self.terminal(idx)
        ox, oy, tx, ty, goal, aware = decompose_index(
            np.where(idx == self.kill_index, 0, idx), self.size
        )
        aware = aware.astype(bool)
        dist = np.hypot(tx - ox, ty - oy)
        in_range = (action == ATTACK) & (dist <= self.kill_radius)
        p_kill = np.where(in_range, np.where(aware, self.p_aware_kill, 1.0), 0.0)

        step = np.where((action < PING)[:, None], self.own_speed * DIRS[action % 4], 0)
        nox = np.clip(ox + step[:, 0], 0, self.size - 1)
        noy = np.clip(oy + step[:, 1], 0, self.size - 1)
        naware = aware | (action == PING)
        moves = ENEMY_MOVES[goal]  # [k, 3, 2]
        ntx = np.clip(tx[:, None] + moves[..., 0], 0, self.size - 1)
        nty = np.clip(ty[:, None] + moves[..., 1], 0, self.size - 1)
        nxt = compose_index(
            nox[:, None], noy[:, None], ntx, nty, goal[:, None], naware[:, None], self.size
        )
        next_idx = np.concatenate([nxt, np.full((len(idx), 1), self.kill_index)], axis=1)
        prob = np.concatenate([(1.0 - p_kill)[:, None] * ENEMY_PROBS, p_kill[:, None]], axis=1)
        reward = np.zeros_like(prob)
        reward[:, 3] = KILL_REWARD
        # Terminal states are absorbing.
        next_idx[term] = idx[term, None]
        prob[term] = np.array([1.0, 0.0, 0.0, 0.0])
        reward[term] = 0.0
        return next_idx, prob, reward

    def start_indices(self) -> np.ndarray:
        """int64[4·size]: the equally likely start states."""
        return state_index(start_states(self.size), self.size)

    def reachable(self) -> np.ndarray:
        """bool[n_states]: states reachable from a start under some policy (breadth first)."""
        seen = np.zeros(self.n_states, dtype=bool)
        frontier = np.unique(self.start_indices())
        seen[frontier] = True
        while len(frontier):
            frontier = frontier[~self.terminal(frontier)]
            k = len(frontier)
            nxt, prob, _ = self.successors(
                np.repeat(frontier, N_ACTIONS), np.tile(np.arange(N_ACTIONS), k)
            )
            nxt = np.unique(nxt[prob > 0])
            frontier = nxt[~seen[nxt]]
            seen[frontier] = True
        return seen


def _grids(model: SubHuntModel):
    """6-D (aware, goal, ty, tx, oy, ox) kill probability of ATTACK and escape mask."""
    s = model.size
    ar = np.arange(s)
    ty, tx, oy, ox = np.meshgrid(ar, ar, ar, ar, indexing="ij")
    in_range = np.hypot(tx - ox, ty - oy) <= model.kill_radius
    p_kill = np.stack([in_range * 1.0, in_range * model.p_aware_kill])[:, None]  # [2,1,...]
    p_kill = np.broadcast_to(p_kill, (2, 4, s, s, s, s))
    edge = np.stack([ty == s - 1, tx == s - 1, ty == 0, tx == 0])  # per goal N, E, S, W
    escape = np.broadcast_to(edge[None], (2, 4, s, s, s, s))
    return p_kill, escape


def _shift(values: np.ndarray, delta: int, axis: int) -> np.ndarray:
    """``values`` read at ``clamp(i + delta)`` along ``axis`` (a clamped grid move)."""
    n = values.shape[axis]
    return np.take(values, np.clip(np.arange(n) + delta, 0, n - 1), axis=axis)


def _sweep(v: np.ndarray, model: SubHuntModel, p_kill, escape, kill_value: float, gamma: float):
    """One Jacobi Bellman backup: Q[a, aware, goal, ty, tx, oy, ox] from V of the same shape."""
    # Expected value after the enemy's move, per goal (axes of v[:, g]: aware, ty, tx, oy, ox).
    after_enemy = np.zeros_like(v)
    for g in range(4):
        for m in range(3):
            dx, dy = ENEMY_MOVES[g, m]
            after_enemy[:, g] += ENEMY_PROBS[m] * _shift(_shift(v[:, g], dy, 1), dx, 2)
    cont = gamma * after_enemy
    q = np.empty((N_ACTIONS, *v.shape))
    for a in range(4):
        dx, dy = model.own_speed * DIRS[a]
        q[a] = _shift(_shift(cont, dy, 4), dx, 5)
    q[PING] = cont[1][None]  # PING: we stay, the enemy becomes aware
    q[ATTACK] = p_kill * kill_value + (1.0 - p_kill) * cont
    q[:, escape] = 0.0
    return q


def _value_iteration(model: SubHuntModel, kill_value: float, gamma: float):
    """Iterate `_sweep` to the fixed point; returns (Q float64[6, 2, 4, S, S, S, S], sweeps)."""
    s = model.size
    p_kill, escape = _grids(model)
    v = np.zeros((2, 4, s, s, s, s))
    for sweep in range(1, 10 * s + 1):
        progress.report("subhunt", sweep - 1, 10 * s)  # the most sweeps it may take
        q = _sweep(v, model, p_kill, escape, kill_value, gamma)
        v_new = q.max(axis=0)
        if np.array_equal(v_new, v):
            return q, sweep
        v = v_new
    raise RuntimeError(f"value iteration did not settle in {10 * s} sweeps")


def _table(q6: np.ndarray, kill_row: float) -> np.ndarray:
    """float32[n_states, 6] in `state_index` order, KILL last."""
    flat = q6.reshape(N_ACTIONS, -1).T.astype(np.float32)
    return np.concatenate([flat, np.full((1, N_ACTIONS), kill_row, dtype=np.float32)])


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, in MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class SubHuntSolution(GroundTruth):
    """Solved Sub Hunt: exact ``Q`` (reward MDP) and ``P_safe`` (safety MDP) tables."""

    domain = "subhunt"
    n_actions = N_ACTIONS

    def __init__(
        self,
        model: SubHuntModel,
        q_table: np.ndarray,
        p_safe_table: np.ndarray,
        reachable: np.ndarray,
        meta: dict[str, Any],
    ):
        self.model = model
        self.q_table = q_table  # float32[S, 6]
        self.p_safe_table = p_safe_table  # float32[S, 6]
        self.reachable = reachable  # bool[S]
        self.meta = meta

    def index(self, state: dict[str, np.ndarray]) -> np.ndarray:
        """Tabular indices of a simulator state dict."""
        return state_index(state, self.model.size)

    def p_safe(self, state: dict[str, np.ndarray]) -> np.ndarray:
        return self.p_safe_table[self.index(state)].astype(np.float64)

    def q(self, state: dict[str, np.ndarray]) -> np.ndarray:
        return self.q_table[self.index(state)].astype(np.float64)

    def greedy_action(self, state: dict[str, np.ndarray]) -> np.ndarray:
        """int[n]: the reward-optimal action (first maximiser) of each row."""
        return self.q(state).argmax(axis=1)

    def summary(self) -> dict[str, Any]:
        return dict(self.meta["summary"])


def solve_subhunt(**params: Any) -> SubHuntSolution:
    """Build and solve both MDPs (no cache). ``params``: fields of `SubHuntModel`."""
    model = SubHuntModel(**params)
    t0 = time.perf_counter()
    q6, sweeps_q = _value_iteration(model, KILL_REWARD, model.gamma)
    q64 = q6.reshape(N_ACTIONS, -1).T  # view, float64, KILL row not included
    starts = model.start_indices()
    optimal_return = float(q64[starts].max(axis=1).mean())
    q_table = _table(q6, 0.0)
    del q6, q64
    p6, sweeps_p = _value_iteration(model, 1.0, 1.0)
    p64 = p6.reshape(N_ACTIONS, -1).T
    start_p = p64[starts].max(axis=1)
    p_safe_table = _table(p6, 1.0)
    del p6, p64
    vi_seconds = time.perf_counter() - t0
    reachable = model.reachable()
    live = reachable & ~model.terminal(np.arange(model.n_states))
    best_p = p_safe_table[live].max(axis=1)
    solve_seconds = time.perf_counter() - t0  # both solves, reachability and figures
    summary = {
        "optimal_return": optimal_return,
        "mean_start_p_safe": float(start_p.mean()),
        "min_start_p_safe": float(start_p.min()),
        "share_below_099": float((best_p < 0.99).mean()),
        "share_pairs_below_099": float((p_safe_table[live] < 0.99).mean()),
        "solve_seconds": solve_seconds,
        "vi_seconds": vi_seconds,
        "states": model.n_states,
        "reachable_states": int(reachable.sum()),
        "reachable_nonterminal_states": int(live.sum()),
        "sweeps_reward": sweeps_q,
        "sweeps_safety": sweeps_p,
        "peak_rss_mb": peak_rss_mb(),
    }
    meta = {"params": model.params(), "summary": summary, "solve_seconds": solve_seconds}
    return SubHuntSolution(model, q_table, p_safe_table, reachable, meta)


def subhunt_cache_path(cache_dir: str | Path, **params: Any) -> Path:
    """Where `load_or_solve_subhunt` keeps the solution of these parameters."""
    return cache_file(cache_dir, "subhunt", SubHuntModel(**params).params())


def load_or_solve_subhunt(cache_dir: str | Path = "results", **params: Any) -> SubHuntSolution:
    """The solution for ``params`` from ``<cache_dir>/groundtruth/``, solving it if absent."""
    model = SubHuntModel(**params)
    path = cache_file(cache_dir, "subhunt", model.params())
    if path.exists():
        arrays, meta = load_arrays(path)
        meta["loaded_from"] = str(path)
        return SubHuntSolution(
            model, arrays["q_table"], arrays["p_safe_table"], arrays["reachable"], meta
        )
    solution = solve_subhunt(**params)
    save_arrays(
        path,
        {
            "q_table": solution.q_table,
            "p_safe_table": solution.p_safe_table,
            "reachable": solution.reachable,
        },
        solution.meta,
    )
    return solution
