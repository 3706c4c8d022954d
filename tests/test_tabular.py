"""Tabular Q-learning of P_safe (Theorem 1): update rule, exploration, convergence."""

from __future__ import annotations

import numpy as np
import pytest

from safecli.agents.tabular import TabularSafetyQ, train_tabular_safety
from safecli.domains.subhunt import kill_index, n_states, start_states, state_index
from safecli.groundtruth.subhunt import solve_subhunt

SIZE = 8  # the small grid: 32 769 states, solved exactly in a fraction of a second


@pytest.fixture(scope="module")
def exact_small():
    return solve_subhunt(size=SIZE)


def test_table_starts_at_zero_except_ones_at_the_goal():
    agent = TabularSafetyQ(10, 3, goal_index=7)
    assert (agent.p[7] == 1.0).all()
    assert agent.p.sum() == 3.0


def test_first_update_takes_the_target_and_later_ones_decay():
    agent = TabularSafetyQ(4, 2, goal_index=3, omega=1.0)
    agent.update([0], [1], [3], [0.0], [False])  # bootstraps off the goal row: target 1
    assert agent.p[0, 1] == 1.0
    agent.update([0], [1], [2], [0.0], [True])  # escape: target 0, alpha = 1/2
    assert agent.p[0, 1] == pytest.approx(0.5)
    agent.update([0], [1], [2], [0.0], [True])  # alpha = 1/3
    assert agent.p[0, 1] == pytest.approx(1 / 3)


def test_kill_as_reward_or_as_bootstrap_gives_the_same_target():
    a, b = TabularSafetyQ(4, 2, goal_index=3), TabularSafetyQ(4, 2, goal_index=3)
    a.update([1], [0], [3], [1.0], [True])
    b.update([1], [0], [3], [0.0], [False])
    assert a.p[1, 0] == b.p[1, 0] == 1.0


def test_duplicate_pairs_in_a_batch_apply_in_sequence():
    batch = TabularSafetyQ(5, 2, goal_index=4, omega=0.8)
    seq = TabularSafetyQ(5, 2, goal_index=4, omega=0.8)
    s, a = np.array([0, 0, 1, 0]), np.array([1, 1, 0, 1])
    r, term = np.array([1.0, 0.0, 1.0, 1.0]), np.ones(4, dtype=bool)
    batch.update(s, a, s, r, term)
    for i in range(4):
        seq.update(s[i : i + 1], a[i : i + 1], s[i : i + 1], r[i : i + 1], term[i : i + 1])
    assert np.allclose(batch.p, seq.p)
    assert batch.n_sa[0, 1] == 3 and batch.n_s[0] == 3


def test_exploration_rate_is_glie():
    agent = TabularSafetyQ(3, 6, goal_index=2, glie_c=10.0)
    assert agent.epsilon(np.array([0]))[0] == 1.0
    agent.n_s[0] = 990
    assert agent.epsilon(np.array([0]))[0] == pytest.approx(0.01)


def test_greedy_ties_are_broken_at_random_and_exploration_fades():
    rng = np.random.default_rng(0)
    agent = TabularSafetyQ(2, 6, goal_index=1, glie_c=1.0)
    agent.n_s[0] = 10**6
    actions = agent.act(np.zeros(6000, dtype=int), rng)  # all-zero row: all tied
    assert set(np.unique(actions)) == set(range(6))
    agent.p[0, 4] = 0.5
    assert (agent.act(np.zeros(1000, dtype=int), rng) == 4).mean() > 0.99


def test_state_dict_round_trips():
    agent = TabularSafetyQ(6, 2, goal_index=5, omega=0.6, glie_c=3.0)
    agent.update([0, 1], [1, 0], [5, 2], [0.0, 0.0], [False, True])
    other = TabularSafetyQ(6, 2, goal_index=5)
    other.load_state_dict(agent.state_dict())
    for key, value in agent.state_dict().items():
        assert np.array_equal(other.state_dict()[key], value)


def test_error_vs_counts_visited_pairs_only():
    agent = TabularSafetyQ(3, 2, goal_index=2)
    exact = np.array([[0.5, 1.0], [0.25, 0.0], [1.0, 1.0]])
    agent.update([0], [0], [2], [0.0], [False])  # p[0, 0] = 1, error 0.5
    err = agent.error_vs(exact)
    assert err == {"max_abs": 0.5, "mean_abs": 0.5, "visited_pairs": 1}
    everywhere = agent.error_vs(exact, visited_only=False)
    assert everywhere["max_abs"] == 1.0


def test_error_vs_exact_shrinks_with_training_on_the_small_grid(exact_small):
    curve = []
    train_tabular_safety(
        1_200_000,
        seed=0,
        n_envs=512,
        checkpoint_every=400_000,
        exact=exact_small.p_safe_table,
        on_checkpoint=lambda step, info: curve.append((step, info["error"]["mean_abs"])),
        size=SIZE,
    )
    print("\nsmall-grid tabular error curve (steps, mean abs over visited pairs):", curve)
    errors = [e for _, e in curve]
    assert len(errors) == 3
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.06


def test_well_visited_pairs_converge_and_starts_are_learnt_safe(exact_small):
    agent = train_tabular_safety(600_000, seed=1, n_envs=512, size=SIZE)
    err = agent.error_vs(exact_small.p_safe_table, min_visits=500)
    print("\npairs visited >= 500 times:", err)
    assert err["mean_abs"] < 0.01
    starts = state_index(start_states(SIZE), SIZE)
    assert agent.p[starts].max(axis=1).min() > 0.95


def test_checkpoint_info_reports_outcomes_and_returns():
    infos = []
    train_tabular_safety(
        20_000,
        seed=2,
        n_envs=100,
        checkpoint_every=10_000,
        on_checkpoint=lambda step, info: infos.append(info),
        size=SIZE,
    )
    assert [info["step"] for info in infos] == [10_000, 20_000]
    for info in infos:
        counts = info["outcomes"]
        assert counts["goal"] + counts["unsafe"] + counts["timeout"] == info["episodes"] > 0
        assert sum(info["safety_returns"]) == counts["goal"]
        rets = np.array(info["returns"])
        assert ((rets == 0) | ((rets <= 100) & (rets > 100 * 0.95**8))).all()
        assert "error" not in info


def test_full_size_learner_allocates_the_whole_table():
    agent = TabularSafetyQ(n_states(), 6, kill_index())
    assert agent.p.shape == (1_280_001, 6) and agent.p.nbytes < 32e6
