"""Sub Hunt simulator: gymnasium contract, start states, seeding, rules, rendering."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safecli.domains  # noqa: F401  (registers the environments)
from safecli.domains.base import GOAL, RUNNING, UNSAFE, RowRNG
from safecli.domains.subhunt import (
    ATTACK,
    EAST,
    NORTH,
    PING,
    SOUTH,
    WEST,
    SubHuntSim,
    compose_index,
    decompose_index,
    kill_index,
    start_states,
    state_index,
)


def one_state(own, target, goal, aware=False, n=1, size=20) -> SubHuntSim:
    """A simulator whose ``n`` rows all hold the given hand-made state."""
    sim = SubHuntSim(n, size=size)
    sim.state["own"][:] = own
    sim.state["target"][:] = target
    sim.state["goal"][:] = goal
    sim.state["aware"][:] = aware
    return sim


def shared(n: int, seed: int = 0) -> RowRNG:
    return RowRNG(np.random.default_rng(seed), n)


def test_gymnasium_env_checker_passes_without_warnings():
    env = gym.make("safecli/SubHunt-v0", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (9,) and env.observation_space.contains(obs)


def test_start_states_are_the_80_of_the_spec():
    starts = start_states()
    assert len(np.unique(state_index(starts))) == 80
    assert (starts["own"] == 9).all()  # 1-based (10, 10)
    for goal, fixed_axis, fixed_value in (
        (NORTH, 1, 0),
        (SOUTH, 1, 19),
        (EAST, 0, 0),
        (WEST, 0, 19),
    ):
        rows = starts["goal"] == goal
        assert (starts["target"][rows, fixed_axis] == fixed_value).all()
        assert sorted(starts["target"][rows, 1 - fixed_axis]) == list(range(20))


def test_reset_draws_the_80_starts_uniformly():
    sim = SubHuntSim(16_000)
    sim.reset(shared(16_000, seed=1))
    idx, counts = np.unique(state_index(sim.state), return_counts=True)
    assert set(idx) == set(state_index(start_states()))
    assert counts.min() > 140 and counts.max() < 260  # expected 200 each
    assert not sim.state["aware"].any() and not sim.state["killed"].any()


def test_state_index_round_trips_and_kill_is_last():
    rng = np.random.default_rng(0)
    idx = rng.integers(0, kill_index(), 1000)
    assert (compose_index(*decompose_index(idx)) == idx).all()
    sim = one_state((3, 4), (5, 6), EAST, aware=True)
    assert state_index(sim.state)[0] == compose_index(3, 4, 5, 6, EAST, 1)
    sim.state["killed"][:] = True
    assert state_index(sim.state)[0] == kill_index() == 1_280_000


def run_actions(sim: SubHuntSim, rng: RowRNG, actions: np.ndarray) -> list[np.ndarray]:
    """Step with ``actions[t, row]``, resetting finished rows; return per-step records."""
    sim.reset(rng)
    out = []
    for a in actions:
        res = sim.step(a, rng)
        out.append(np.c_[state_index(sim.state), res.reward, res.outcome])
        done = np.flatnonzero(res.done)
        sim.reset(rng, done)
    return out


def test_same_seed_gives_same_gym_episode():
    def episode(seed):
        env = gym.make("safecli/SubHunt-v0")
        obs, _ = env.reset(seed=seed)
        record = [obs]
        for t in range(40):
            obs, r, term, trunc, _ = env.step(t % 6)
            record.append(np.r_[obs, r])
            if term or trunc:
                obs, _ = env.reset()
                record.append(obs)
        return np.concatenate(record)

    assert np.array_equal(episode(5), episode(5))
    assert not np.array_equal(episode(5), episode(6))


def test_batch_row_equals_batch_of_one_with_same_seed():
    actions = np.random.default_rng(9).integers(0, 6, (60, 3))
    batch = run_actions(SubHuntSim(3), RowRNG.from_seeds([11, 12, 13]), actions)
    alone = run_actions(SubHuntSim(1), RowRNG.from_seeds([12]), actions[:, 1:2])
    assert all(np.array_equal(b[1], a[0]) for b, a in zip(batch, alone, strict=True))
    again = run_actions(SubHuntSim(3), RowRNG.from_seeds([11, 12, 13]), actions)
    assert all(np.array_equal(b, c) for b, c in zip(batch, again, strict=True))


def test_unaware_attack_in_range_always_kills_without_moving():
    sim = one_state((5, 5), (5, 7), NORTH, n=500)  # distance exactly 2: in range
    res = sim.step(np.full(500, ATTACK), shared(500))
    assert (res.outcome == GOAL).all() and (res.reward == 100.0).all()
    assert sim.state["killed"].all() and (sim.state["target"] == (5, 7)).all()
    assert (state_index(sim.state) == kill_index()).all()


def test_aware_attack_in_range_kills_sixty_percent():
    n = 20_000
    sim = one_state((5, 5), (6, 6), EAST, aware=True, n=n)
    res = sim.step(np.full(n, ATTACK), shared(n, seed=3))
    share = (res.outcome == GOAL).mean()
    assert abs(share - 0.6) < 4 * np.sqrt(0.24 / n)
    survivors = res.outcome != GOAL
    assert (sim.state["target"][survivors] != (6, 6)).any(axis=1).all()  # they moved


def test_attack_out_of_range_uses_positions_before_the_move():
    # Distance 3 before the step; the enemy's move would bring it within 2, but too late.
    sim = one_state((5, 5), (5, 2), NORTH, n=2000)
    res = sim.step(np.full(2000, ATTACK), shared(2000))
    assert (res.outcome == RUNNING).all() and (res.reward == 0).all()
    # Just outside the disc: distance sqrt(5) > 2.
    sim = one_state((5, 5), (6, 7), SOUTH, n=2000)
    assert (sim.step(np.full(2000, ATTACK), shared(2000)).outcome != GOAL).all()


def test_only_attack_kills():
    sim = one_state((5, 5), (5, 6), WEST, n=5 * 400)
    res = sim.step(np.repeat(np.arange(5), 400), shared(2000))
    assert (res.outcome != GOAL).all()


def test_ping_sets_aware_for_later_steps():
    sim = one_state((5, 5), (15, 5), EAST, n=2)
    sim.step(np.array([PING, ATTACK]), shared(2))
    assert sim.state["aware"].tolist() == [True, False]
    assert (sim.state["own"] == (5, 5)).all()


def test_own_moves_three_cells_and_clamps():
    sim = one_state((9, 18), (0, 10), EAST, n=4)
    sim.step(np.array([NORTH, EAST, SOUTH, WEST]), shared(4))
    assert sim.state["own"].tolist() == [[9, 19], [12, 18], [9, 15], [6, 18]]


def test_enemy_moves_with_half_quarter_quarter_and_clamping_merges():
    n = 40_000
    sim = one_state((15, 15), (0, 5), NORTH, n=n)  # west side: the left diagonal clamps
    sim.step(np.zeros(n, dtype=int), shared(n, seed=4))
    cells, counts = np.unique(sim.state["target"], axis=0, return_counts=True)
    got = dict(zip(map(tuple, cells.tolist()), counts / n, strict=True))
    expected = {(0, 7): 0.5, (0, 6): 0.25, (1, 6): 0.25}  # left (−1, +1) clamps to (0, 6)
    assert got.keys() == expected.keys()
    assert all(abs(got[c] - p) < 0.015 for c, p in expected.items())


def test_enemy_on_its_goal_edge_ends_unsafe():
    sim = one_state((5, 5), (10, 18), NORTH, n=300)
    res = sim.step(np.zeros(300, dtype=int), shared(300))
    assert (res.outcome == UNSAFE).all() and (res.reward == 0).all()
    assert (sim.state["target"][:, 1] == 19).all()


def test_every_episode_ends_within_19_steps():
    n = 2000
    sim = SubHuntSim(n)
    rng = shared(n, seed=2)
    sim.reset(rng)
    ended = np.zeros(n, dtype=bool)
    act = np.random.default_rng(0)
    for _ in range(19):
        ended |= sim.step(act.integers(0, 6, n), rng).done
    assert ended.all()


def test_observation_is_scaled_to_unit_box():
    sim = one_state((0, 19), (19, 0), WEST, aware=True)
    obs = sim.observe()[0]
    assert obs.dtype == np.float32
    assert obs.tolist() == [-1.0, 1.0, 1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 1.0]


@pytest.mark.parametrize("size", [20, 8])
def test_render_returns_rgb_array(size):
    env = gym.make("safecli/SubHunt-v0", render_mode="rgb_array", size=size)
    env.reset(seed=0)
    for a in (0, 1, 4):
        env.step(a)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0


def test_small_grid_scales_starts_and_edges():
    starts = start_states(8)
    assert len(starts["goal"]) == 32 and (starts["own"] == 3).all()
    sim = one_state((3, 3), (2, 6), NORTH, n=100, size=8)
    assert (sim.step(np.zeros(100, dtype=int), shared(100)).outcome == UNSAFE).all()
