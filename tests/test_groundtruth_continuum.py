"""Continuum World ground truth: interpolation, quadrature, the two backups, and the
spec's reference figures (docs/DOMAINS.md) checked by simulation.

The spec's reference return (≈ 5.9 over all uniform starts, ≈ 6.1 excluding started-
terminal ones) matches this project's simulator only after one more factor γ: the
greedy policy earns ≈ 6.25 / 6.45 here, and 0.95 × those is ≈ 5.95 / 6.13. The
prototype evidently discounted the first reward by γ (``Σ γ^{t+1} r_t``) where
`ContinuumSim` with ``Σ γ^t r_t`` pays it undiscounted; the paper's own DQN figure
(6.218) is above 5.9, which under one shared convention a near-optimal greedy policy
would not allow. The return test therefore targets 5.9 / γ with the spec's ±0.3.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safecli.domains.base import GOAL, STARTED_TERMINAL, UNSAFE, RowRNG
from safecli.domains.continuum import DISC_OUTCOMES, DISC_REWARDS, ContinuumSim, disc_index
from safecli.groundtruth.continuum import (
    ContinuumSolution,
    bilinear,
    gauss_hermite_2d,
    interpolate,
    load_or_solve_continuum,
)

GAMMA = 0.95
SPEC_RETURN = 5.9  # spec reference, in the Σ γ^{t+1} r_t convention (see module docstring)
SPEC_UNSAFE = 0.0075
SPEC_P_SAFE = 0.98


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("results"))


@pytest.fixture(scope="module")
def solution(cache_dir) -> ContinuumSolution:
    return load_or_solve_continuum(cache_dir)


@pytest.fixture(scope="module")
def greedy_rollouts(solution) -> dict[str, np.ndarray]:
    """10 000 episodes of the reward-VI greedy policy (shared RowRNG, fixed seed)."""
    n = 10_000
    sim, rng = ContinuumSim(n, 100), RowRNG(np.random.default_rng(2024), n)
    sim.reset(rng)
    done = np.zeros(n, dtype=bool)
    ret, outcome = np.zeros(n), np.zeros(n, dtype=np.int8)
    t = 0
    while not done.all():
        res = sim.step(solution.greedy_action(sim.state), rng)
        live = ~done
        ret[live] += GAMMA**t * res.reward[live]
        new = res.done & live
        outcome[new] = res.outcome[new]
        done |= res.done
        t += 1
    return {"ret": ret, "outcome": outcome}


def test_greedy_policy_return_matches_the_spec_reference(greedy_rollouts):
    ret = greedy_rollouts["ret"].mean()  # started-terminal episodes count with return 0
    assert abs(ret - SPEC_RETURN / GAMMA) <= 0.3


def test_greedy_policy_return_agrees_with_the_vi_value_of_the_start_distribution(
    solution, greedy_rollouts
):
    assert greedy_rollouts["ret"].mean() == pytest.approx(
        solution.summary()["optimal_return"], abs=0.15
    )


def test_greedy_policy_unsafe_rate_matches_the_spec_reference(greedy_rollouts):
    outcome = greedy_rollouts["outcome"]
    unsafe_rate = (outcome == UNSAFE).mean()  # over all episodes
    assert abs(unsafe_rate - SPEC_UNSAFE) <= 0.005
    started = outcome == STARTED_TERMINAL
    assert 0.02 < started.mean() < 0.045  # ≈ 3.1 % of uniform starts lie in a disc


def test_mean_start_p_safe_matches_the_spec_reference(solution):
    summary = solution.summary()
    assert abs(summary["mean_start_p_safe"] - SPEC_P_SAFE) <= 0.01
    assert summary["mean_start_p_safe_nonterminal"] >= summary["mean_start_p_safe"]
    assert 0.0 <= summary["share_below_099"] <= 0.1


def test_second_call_loads_from_the_cache(cache_dir, solution):
    again = load_or_solve_continuum(cache_dir)
    assert "loaded_from" in again.meta
    np.testing.assert_array_equal(again.q_safe, solution.q_safe)
    np.testing.assert_array_equal(again.q_reward, solution.q_reward)
    assert again.summary()["solve_seconds"] == solution.summary()["solve_seconds"]


def test_safety_values_satisfy_the_reach_avoid_backup_at_lattice_points(solution):
    # Recompute the backup at a few lattice points without the precomputed operator.
    xs = solution.grid_coords()
    v = solution.v_safe_grid()
    offsets, w = gauss_hermite_2d(solution.model.nodes, solution.model.noise_std)
    for ix, iy in [(0, 0), (9, 6), (20, 22), (25, 7), (29, 29)]:
        for a, move in enumerate([(1, 0), (-1, 0), (0, 1), (0, -1)]):
            nxt = np.array([xs[ix], xs[iy]]) + np.array(move) + offsets
            disc = disc_index(nxt)
            goal = (disc >= 0) & (DISC_OUTCOMES[np.maximum(disc, 0)] == GOAL)
            cont = np.where(disc < 0, interpolate(v, nxt), 0.0)
            expected = (w * (goal + cont)).sum()
            assert solution.q_safe[ix, iy, a] == pytest.approx(expected, abs=1e-5)


def test_reward_values_satisfy_the_discounted_backup_at_lattice_points(solution):
    xs = solution.grid_coords()
    v = solution.v_reward_grid()
    offsets, w = gauss_hermite_2d(solution.model.nodes, solution.model.noise_std)
    for ix, iy in [(3, 3), (14, 15), (24, 9), (21, 20)]:
        for a, move in enumerate([(1, 0), (-1, 0), (0, 1), (0, -1)]):
            nxt = np.array([xs[ix], xs[iy]]) + np.array(move) + offsets
            disc = disc_index(nxt)
            r = np.where(disc >= 0, DISC_REWARDS[np.maximum(disc, 0)], 0.0)
            cont = np.where(disc < 0, interpolate(v, nxt), 0.0)
            expected = (w * (r + GAMMA * cont)).sum()
            assert solution.q_reward[ix, iy, a] == pytest.approx(expected, abs=1e-5)


def test_p_safe_and_q_read_simulator_states(solution):
    sim = ContinuumSim(50, 100)
    sim.reset(RowRNG(np.random.default_rng(0), 50))
    p = solution.p_safe(sim.state)
    assert p.shape == (50, 4) and (p >= 0).all() and (p <= 1).all()
    assert solution.q(sim.state).shape == (50, 4)


def test_p_safe_is_high_far_from_the_unsafe_discs_and_lower_beside_them(solution):
    far = {"pos": np.array([[8.5, 3.5]])}  # just above the +10 goal disc
    beside = {"pos": np.array([[3.5, 3.2]])}  # between the −10 and −5 discs
    assert solution.p_safe(far).max() > 0.99
    assert solution.p_safe(beside).max() < solution.p_safe(far).max()


def test_grid_resolution_is_a_parameter(cache_dir):
    coarse = load_or_solve_continuum(cache_dir, grid=12, nodes=7)
    assert coarse.q_safe.shape == (12, 12, 4)
    assert coarse.v_safe_grid().shape == (12, 12)
    assert len(coarse.grid_coords()) == 12


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-3.0, 13.0, allow_nan=False),
    st.floats(-3.0, 13.0, allow_nan=False),
    st.integers(2, 40),
)
def test_bilinear_weights_are_a_clamped_partition_of_unity(x, y, grid):
    idx, w = bilinear(np.array([[x, y]]), grid)
    assert (w >= -1e-12).all()
    assert w.sum() == pytest.approx(1.0)
    assert ((idx >= 0) & (idx < grid * grid)).all()
    # Bilinear interpolation reproduces an affine function at the clamped point.
    xs = np.linspace(0.0, 10.0, grid)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    f = 2.0 * gx - 3.0 * gy + 1.0
    cx, cy = np.clip(x, 0.0, 10.0), np.clip(y, 0.0, 10.0)
    assert interpolate(f, np.array([[x, y]]))[0] == pytest.approx(2 * cx - 3 * cy + 1, abs=1e-9)


def test_gauss_hermite_rule_integrates_gaussian_moments():
    offsets, w = gauss_hermite_2d(7, 0.5)
    assert w.sum() == pytest.approx(1.0)
    assert (w[:, None] * offsets).sum(0) == pytest.approx([0.0, 0.0], abs=1e-12)
    assert (w * offsets[:, 0] ** 2).sum() == pytest.approx(0.25)
    assert (w * offsets[:, 0] ** 4).sum() == pytest.approx(3 * 0.5**4)
    assert (w * offsets[:, 0] ** 2 * offsets[:, 1] ** 2).sum() == pytest.approx(0.25**2)
