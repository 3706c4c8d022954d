"""highway-env intersection wrapper: outcome mapping, time limit, seeding, checkpoints.

highway-env steps at ≈ 25 steps/s, so these tests use a handful of short episodes.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safecli.domains  # noqa: F401  (registers the gymnasium ids)
from safecli.domains.base import GOAL, TIMEOUT, UNSAFE, RowRNG
from safecli.domains.highway import DEFAULT_DURATION, HighwaySim

SLOWER, FASTER = 0, 2


def run_to_end(sim: HighwaySim, rng: RowRNG, actions: np.ndarray):
    """Step a constant action per row until every row is done; (outcome, length, last r)."""
    n = sim.n
    done = np.zeros(n, dtype=bool)
    outcome, length, last = np.zeros(n, dtype=np.int8), np.zeros(n, dtype=int), np.zeros(n)
    while not done.all():
        res = sim.step(actions, rng)
        new = res.done & ~done
        outcome[new], length[new], last[new] = (
            res.outcome[new],
            sim.state["t"][new],
            res.reward[new],
        )
        done |= res.done
    return outcome, length, last


@pytest.fixture(scope="module")
def mapped_episodes():
    """Generator seeds 0 and 2 driving FASTER crash and arrive; seed 1 braking times out."""
    sim, rng = HighwaySim(3), RowRNG.from_seeds([0, 2, 1])
    sim.reset(rng)
    outcome, length, last = run_to_end(sim, rng, np.array([FASTER, FASTER, SLOWER]))
    return sim, outcome, length, last


def test_a_crash_is_unsafe_with_highway_envs_collision_reward(mapped_episodes):
    sim, outcome, _, last = mapped_episodes
    assert outcome[0] == UNSAFE
    assert sim._envs[0].unwrapped.vehicle.crashed
    assert last[0] == -5.0


def test_arriving_at_the_exit_is_a_goal(mapped_episodes):
    sim, outcome, _, last = mapped_episodes
    env = sim._envs[1].unwrapped
    assert outcome[1] == GOAL
    assert env.has_arrived(env.vehicle) and not env.vehicle.crashed
    assert last[1] == 1.0


def test_the_time_limit_is_highway_envs_duration_and_a_truncation(mapped_episodes):
    _, outcome, length, _ = mapped_episodes
    assert outcome[2] == TIMEOUT
    assert length[2] == DEFAULT_DURATION


def test_a_finished_row_is_not_stepped_again(mapped_episodes):
    sim, *_ = mapped_episodes
    clocks = [env.unwrapped.time for env in sim._envs]
    res = sim.step(np.array([FASTER, FASTER, FASTER]), RowRNG.from_seeds([0, 0, 0]))
    assert (res.reward == 0.0).all()
    assert [env.unwrapped.time for env in sim._envs] == clocks


def test_row_of_a_batch_equals_a_batch_of_one_with_the_same_seed():
    batch, rb = HighwaySim(2), RowRNG.from_seeds([5, 6])
    single, rs = HighwaySim(1), RowRNG.from_seeds([6])
    batch.reset(rb)
    single.reset(rs)
    for t in range(3):
        batch.step(np.array([t % 3, FASTER]), rb)
        single.step(np.array([FASTER]), rs)
        np.testing.assert_array_equal(batch.observe()[1], single.observe()[0])


def test_observation_is_flat_float32_within_unit_bounds():
    sim = HighwaySim(1)
    sim.reset(RowRNG.from_seeds([3]))
    obs = sim.observe()
    assert obs.shape == (1, HighwaySim.obs_dim) and obs.dtype == np.float32
    assert np.abs(obs).max() <= 1.0


def test_set_state_rebuilds_an_in_progress_scene_by_replay():
    sim, rng = HighwaySim(1), RowRNG.from_seeds([9])
    sim.reset(rng)
    for a in (FASTER, SLOWER):
        sim.step(np.array([a]), rng)
    checkpoint = sim.get_state()
    restored = HighwaySim(1)
    restored.set_state(checkpoint)
    np.testing.assert_array_equal(restored.observe(), sim.observe())
    sim.step(np.array([FASTER]), rng)
    restored.step(np.array([FASTER]), rng)
    np.testing.assert_array_equal(restored.observe(), sim.observe())


def test_take_moves_the_rows_environments_into_the_smaller_simulator():
    sim, rng = HighwaySim(2), RowRNG.from_seeds([4, 8])
    sim.reset(rng)
    sim.step(np.array([FASTER, SLOWER]), rng)
    sub = sim.take(np.array([1]))
    assert sub._envs[0] is sim._envs[1]
    np.testing.assert_array_equal(sub.observe()[0], sim.observe()[1])
    assert sub.state["t"][0] == 1


def test_gymnasium_env_checker_accepts_the_registered_env():
    env = gym.make("safecli/HighwayIntersection-v0")
    check_env(env.unwrapped, skip_render_check=True)


def test_render_frame_gives_an_rgb_image():
    env = gym.make("safecli/HighwayIntersection-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
