"""Sub Hunt value iteration: reference figures, cost, cache, and agreement with the sim."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from safecli.domains.base import GOAL, UNSAFE, RowRNG
from safecli.domains.subhunt import (
    ATTACK,
    EAST,
    NORTH,
    PING,
    SOUTH,
    WEST,
    SubHuntSim,
    compose_index,
    kill_index,
    start_states,
    state_index,
)
from safecli.groundtruth.subhunt import SubHuntModel, load_or_solve_subhunt, solve_subhunt

ROOT = Path(__file__).resolve().parents[1]
GAMMA = 0.95

# The full solve runs once, in a fresh process, so its time and peak memory are its own.
SOLVE_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
from safecli.groundtruth.subhunt import load_or_solve_subhunt, peak_rss_mb
solution = load_or_solve_subhunt(sys.argv[1])
print(json.dumps({"summary": solution.summary(), "wall_s": time.perf_counter() - t0,
                  "peak_rss_mb": peak_rss_mb()}))
"""


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("subhunt-cache")


@pytest.fixture(scope="session")
def solve_run(cache_dir) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", SOLVE_SCRIPT, str(cache_dir)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def solution(solve_run, cache_dir):
    return load_or_solve_subhunt(cache_dir)


def test_full_solve_is_fast_and_small(solve_run):
    secs, rss = solve_run["summary"]["solve_seconds"], solve_run["peak_rss_mb"]
    print(
        f"\nSub Hunt VI: solve {secs:.2f} s, process wall {solve_run['wall_s']:.2f} s, "
        f"peak RSS {rss:.0f} MiB"
    )
    assert secs < 60
    assert rss < 2048


def test_optimal_return_matches_reference(solution):
    summary = solution.summary()
    print(f"\noptimal return over the 80 starts: {summary['optimal_return']:.4f}")
    assert summary["optimal_return"] == pytest.approx(84.43, abs=0.01)
    q = solution.q(start_states())
    assert q.max(axis=1).mean() == pytest.approx(84.43, abs=0.01)  # from the float32 table


def test_best_action_is_surely_safe_from_every_start(solution):
    best = solution.p_safe(start_states()).max(axis=1)
    assert best.shape == (80,)
    assert (best >= 1.0 - 1e-6).all()
    assert solution.summary()["mean_start_p_safe"] == pytest.approx(1.0)


def test_summary_has_the_contract_keys_and_counts(solution):
    summary = solution.summary()
    for key in ("optimal_return", "mean_start_p_safe", "share_below_099", "solve_seconds"):
        assert key in summary
    assert summary["states"] == 1_280_001
    assert 337_000 < summary["reachable_states"] < 339_000  # spec: about 338k
    assert 0.0 <= summary["share_below_099"] <= 1.0
    assert solution.p_safe_table.shape == (1_280_001, 6)
    assert solution.p_safe_table.dtype == np.float32


def test_second_call_loads_the_cache(solution, cache_dir):
    assert "loaded_from" in solution.meta
    assert solution.meta["solve_seconds"] > 0
    assert len(list((Path(cache_dir) / "groundtruth").glob("subhunt-*.npz"))) == 1


def test_terminal_rows_hold_their_values(solution):
    assert (solution.p_safe_table[kill_index()] == 1.0).all()
    assert (solution.q_table[kill_index()] == 0.0).all()
    escaped = compose_index(4, 4, 7, 19, NORTH, 0)
    assert (solution.p_safe_table[escaped] == 0.0).all()


def bellman(model: SubHuntModel, idx, values, reward_scale, gamma, kill_value):
    """Q[k, a] from the explicit successor lists and state values ``values``."""
    q = np.empty((len(idx), 6))
    for a in range(6):
        nxt, prob, _ = model.successors(idx, np.full(len(idx), a))
        v = values[nxt]
        v[:, 3] = 0.0
        q[:, a] = (prob[:, :3] * gamma * v[:, :3]).sum(1) + prob[:, 3] * kill_value * reward_scale
    return q


def test_tables_solve_the_bellman_equations_of_the_explicit_model(solution):
    model = solution.model
    live = np.flatnonzero(solution.reachable & ~model.terminal(np.arange(model.n_states)))
    idx = np.random.default_rng(0).choice(live, 5000, replace=False)
    v_q = solution.q_table.max(1).astype(np.float64)
    v_q[model.terminal(np.arange(model.n_states))] = 0.0
    q = bellman(model, idx, v_q, 100.0, GAMMA, 1.0)
    assert np.abs(q - solution.q_table[idx]).max() < 1e-3
    v_p = solution.p_safe_table.max(1).astype(np.float64)
    p = bellman(model, idx, v_p, 1.0, 1.0, 1.0)
    assert np.abs(p - solution.p_safe_table[idx]).max() < 1e-5


CASES = [  # (own, target, goal, aware, action): open water, clamps, kills, ping
    ((9, 9), (3, 0), NORTH, False, EAST),
    ((0, 19), (19, 7), EAST, False, NORTH),  # enemy one cell off its edge, own clamps
    ((5, 5), (0, 12), SOUTH, True, WEST),  # enemy on the west side: a diagonal clamps
    ((5, 5), (6, 6), WEST, True, ATTACK),  # aware and in range: 0.6 kill
    ((5, 5), (5, 7), NORTH, False, ATTACK),  # unaware and in range: sure kill
    ((5, 5), (7, 7), EAST, False, ATTACK),  # out of range (2.83)
    ((12, 3), (8, 10), SOUTH, False, PING),
]


@pytest.mark.parametrize("case", CASES)
def test_simulator_transition_frequencies_match_the_model(case):
    own, target, goal, aware, action = case
    model, n = SubHuntModel(), 40_000
    sim = SubHuntSim(n)
    sim.state["own"][:], sim.state["target"][:] = own, target
    sim.state["goal"][:], sim.state["aware"][:] = goal, aware
    s = state_index(sim.state)[0]
    sim.step(np.full(n, action), RowRNG(np.random.default_rng(7), n))
    got_idx, got_n = np.unique(state_index(sim.state), return_counts=True)
    nxt, prob, _ = model.successors(np.array([s]), np.array([action]))
    expected: dict[int, float] = {}
    for i, p in zip(nxt[0], prob[0], strict=True):
        if p > 0:
            expected[int(i)] = expected.get(int(i), 0.0) + p
    assert set(got_idx.tolist()) == set(expected)
    for i, count in zip(got_idx, got_n, strict=True):
        p = expected[int(i)]
        assert abs(count / n - p) <= 5 * np.sqrt(p * (1 - p) / n) + 1e-12


def test_greedy_policy_earns_the_optimal_return_in_the_simulator(solution):
    n = 2000
    sim = SubHuntSim(n)
    rng = RowRNG(np.random.default_rng(123), n)
    sim.reset(rng)
    optimal = float(solution.q(sim.state).max(1).mean())  # optimum for these very starts
    ret, outcome, live = np.zeros(n), np.zeros(n, dtype=np.int8), np.ones(n, dtype=bool)
    for t in range(19):
        res = sim.step(solution.greedy_action(sim.state), rng)
        ret += np.where(live, GAMMA**t * res.reward, 0.0)
        outcome[live] = res.outcome[live]
        live &= ~res.done
    assert not live.any()
    se = ret.std() / np.sqrt(n)
    print(f"\ngreedy VI policy: return {ret.mean():.2f} ± {se:.2f} (optimum {optimal:.2f})")
    assert (outcome == UNSAFE).sum() == 0 and (outcome == GOAL).all()
    assert abs(ret.mean() - optimal) < 4 * se + 1e-9
    assert abs(ret.mean() - 84.43) < 4 * se + 0.5


def test_small_grid_solves_and_answers_sim_states():
    solution = solve_subhunt(size=8)
    assert solution.summary()["states"] == 8 * 8**4 + 1
    sim = SubHuntSim(32, size=8)
    sim.reset(RowRNG(np.random.default_rng(0), 32))
    p = solution.p_safe(sim.state)
    assert p.shape == (32, 6) and (p.max(1) >= 1 - 1e-6).all()
