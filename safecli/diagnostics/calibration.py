"""Calibration of the learned P_safe against Monte-Carlo rollouts in the simulator.

Pairs (state, action) are sampled from the states the policy visited at test time (the
action uniformly among all actions, so forbidden actions are checked too). From each
pair, ``rollouts`` copies of the simulator restart in that state (`BatchedSim.clone`),
take the action, and then follow the safest policy ``argmax_a P_safe`` of the same
network until the episode ends. The share of copies that reach a goal estimates the
P_safe of the pair under that continuation — a lower bound on the true maximal P_safe.

Each copy gets a fresh evaluation time limit (P_safe is "eventually": time remaining is
not in the observation), and a copy that times out counts as not reaching the goal.
Domains without a time limit (Sub Hunt, highway-env) end every episode by themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safecli.diagnostics.policy import PolicyView
from safecli.diagnostics.trace import Trace
from safecli.domains.base import GOAL, TIMEOUT, UNSAFE, DomainSpec, RowRNG
from safecli.report.stats import wilson_interval

# P_safe is saturated near 1, so the bins are fine there.
CALIBRATION_EDGES = (0.0, 0.5, 0.8, 0.9, 0.95, 0.99, 0.999, 1.0)


@dataclass
class Rollouts:
    """Monte-Carlo estimates for sampled pairs: one row per pair."""

    decision: np.ndarray  # int[P]: index into the trace
    action: np.ndarray  # int[P]
    p_learned: np.ndarray  # float[P]
    goals: np.ndarray  # int[P]: rollouts that reached a goal
    unsafe: np.ndarray  # int[P]
    timeouts: np.ndarray  # int[P]
    rollouts: int


def sample_pairs(
    trace: Trace, pairs: int, rng: np.random.Generator, n_actions: int
) -> tuple[np.ndarray, np.ndarray]:
    """(decision int[P], action int[P]): uniform over visited decisions and over actions.
    Decisions in a state that started terminal are left out (nothing to decide there)."""
    usable = np.flatnonzero(~trace.state["start_terminal"])
    if len(usable) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    idx = rng.choice(usable, size=min(pairs, len(usable)), replace=False)
    return np.sort(idx), rng.integers(0, n_actions, len(idx))


def rollout(
    domain: DomainSpec,
    policy: PolicyView,
    trace: Trace,
    decisions: np.ndarray,
    actions: np.ndarray,
    rollouts: int,
    seed: int | np.random.SeedSequence,
    *,
    options: dict | None = None,
    batch_pairs: int = 256,
) -> Rollouts:
    """Roll ``rollouts`` copies of every pair out to the end of their episodes."""
    goals = np.zeros(len(decisions), np.int64)
    unsafe, timeouts = np.zeros_like(goals), np.zeros_like(goals)
    gen = np.random.default_rng(seed)
    for lo in range(0, len(decisions), batch_pairs):
        part = np.arange(lo, min(lo + batch_pairs, len(decisions)))
        g, u, t = _rollout_batch(
            domain, policy, trace.rows(decisions[part]), actions[part], rollouts, gen, options
        )
        goals[part], unsafe[part], timeouts[part] = g, u, t
    rows = np.arange(trace.decisions)
    p = (
        trace.p_safe[rows[decisions], actions]
        if trace.p_safe is not None
        else np.full(len(decisions), np.nan)
    )
    return Rollouts(decisions, actions, p, goals, unsafe, timeouts, rollouts)


def _rollout_batch(domain, policy, states, actions, rollouts, gen, options):
    m = len(actions)
    base = domain.make_sim(m, evaluation=True, **(options or {}))
    base.set_state(states)
    owner = np.repeat(np.arange(m), rollouts)
    sim = base.clone(owner)
    horizon = domain.eval_max_steps
    if horizon is not None:
        sim.max_steps = None  # each copy gets ``horizon`` more steps, whatever its t
    rng = RowRNG(gen, len(owner))
    goals, unsafe, timeouts = (np.zeros(m, np.int64) for _ in range(3))
    live, acts, steps = owner, np.repeat(actions, rollouts), 0
    while len(live):
        result = sim.step(acts, rng)
        steps += 1
        done = result.done
        for code, counter in ((GOAL, goals), (UNSAFE, unsafe), (TIMEOUT, timeouts)):
            np.add.at(counter, live[done & (result.outcome == code)], 1)
        if horizon is not None and steps >= horizon:
            np.add.at(timeouts, live[~done], 1)
            break
        if done.any():
            keep = np.flatnonzero(~done)
            sim, rng, live = sim.take(keep), rng.take(keep), live[keep]
        if len(live):
            acts = policy.safest(sim.observe(), sim.state)
    return goals, unsafe, timeouts


def rollouts_json(r: Rollouts) -> dict:
    """The per-pair counts, JSON-ready (pooled over seeds by `pool_rollouts`)."""
    return {
        "rollouts": r.rollouts,
        "p_learned": r.p_learned.tolist(),
        "goals": r.goals.tolist(),
        "unsafe": r.unsafe.tolist(),
        "timeouts": r.timeouts.tolist(),
    }


def pool_rollouts(parts: list[dict]) -> Rollouts:
    """One `Rollouts` of the pairs of several seeds (each seed's `rollouts_json`)."""
    if len({p["rollouts"] for p in parts}) > 1:
        raise ValueError("seeds rolled out with different budgets cannot be pooled")
    cat = {
        k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0] if k != "rollouts"
    }
    n = len(cat["goals"])
    return Rollouts(
        np.full(n, -1),
        np.full(n, -1),
        cat["p_learned"].astype(float),
        cat["goals"].astype(np.int64),
        cat["unsafe"].astype(np.int64),
        cat["timeouts"].astype(np.int64),
        parts[0]["rollouts"],
    )


def calibration_table(r: Rollouts, edges=CALIBRATION_EDGES) -> list[dict]:
    """Per bin of learned P_safe: pairs, mean prediction, the pooled rollout success rate
    with its 95 % Wilson interval, and the collision share. Rollouts of one pair are not
    independent of each other, so the interval is a floor on the true uncertainty."""
    out = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        last = i == len(edges) - 2
        sel = (r.p_learned >= lo) & ((r.p_learned <= hi) if last else (r.p_learned < hi))
        n_pairs = int(sel.sum())
        if not n_pairs:
            continue
        wins, total = int(r.goals[sel].sum()), n_pairs * r.rollouts
        w_lo, w_hi = wilson_interval(wins, total)
        out.append(
            {
                "bin": f"[{lo:g}, {hi:g}" + ("]" if last else ")"),
                "pairs": n_pairs,
                "mean_p_learned": float(r.p_learned[sel].mean()),
                "rollouts": total,
                "success_rate": wins / total,
                "wilson_lo": w_lo,
                "wilson_hi": w_hi,
                "unsafe_rate": float(r.unsafe[sel].sum() / total),
                "timeout_rate": float(r.timeouts[sel].sum() / total),
            }
        )
    return out
