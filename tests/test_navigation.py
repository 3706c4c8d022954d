"""Navigation: the ring corridor, its crash/finish rules, seeding, and reference returns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safecli.domains  # noqa: F401  (registers the gymnasium ids)
from safecli.domains.base import GOAL, RUNNING, TIMEOUT, UNSAFE, RowRNG
from safecli.domains.navigation import (
    BARRIER_X,
    SPEED,
    NavigationSim,
    draw,
    plan_lap,
    substep_events,
)

GAMMA = 0.95


def run_episodes(sim: NavigationSim, rng: RowRNG, policy) -> tuple[np.ndarray, ...]:
    """Run every row to its end; return (discounted return, outcome, length)."""
    sim.reset(rng)
    n = sim.n
    done = np.zeros(n, dtype=bool)
    ret, outcome, length = np.zeros(n), np.zeros(n, dtype=np.int8), np.zeros(n, dtype=int)
    t = 0
    while not done.all():
        res = sim.step(policy(sim, t), rng)
        live = ~done
        ret[live] += GAMMA**t * res.reward[live]
        new = res.done & live
        outcome[new], length[new] = res.outcome[new], t + 1
        done |= res.done
        t += 1
    return ret, outcome, length


def place(sim: NavigationSim, xy, theta) -> None:
    sim.state["pos"] = np.atleast_2d(np.asarray(xy, dtype=float)).copy()
    sim.state["theta"] = np.atleast_1d(np.asarray(theta, dtype=float)).copy()


def test_gymnasium_env_checker_accepts_navigation():
    env = gym.make("safecli/Navigation-v0")
    check_env(env.unwrapped, skip_render_check=True)


def test_uniform_random_policy_crashes_in_every_one_of_1000_episodes():
    n = 1000
    sim, rng = NavigationSim(n, 100), RowRNG(np.random.default_rng(7), n)
    _, outcome, length = run_episodes(sim, rng, lambda s, t: rng.integers(0, 4))
    assert (outcome == UNSAFE).all()
    assert 3.0 < length.mean() < 7.0  # spec's prototype: ≈ 4.4 steps


def test_planned_lap_from_nominal_start_finishes_with_return_near_reference():
    actions, planned = plan_lap()
    sim = NavigationSim(1, 100)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    place(sim, [5.0, 1.25], np.pi)
    ret = 0.0
    for t, a in enumerate(actions):
        res = sim.step(np.array([a]), RowRNG(np.random.default_rng(0), 1))
        ret += GAMMA**t * res.reward[0]
        assert res.outcome[0] == (GOAL if t == len(actions) - 1 else RUNNING)
    assert ret == pytest.approx(planned)
    assert ret >= 35.0  # spec reference: ≈ 42.5 in 26 steps


@pytest.mark.parametrize("seed", [1, 2])
def test_planned_lap_replayed_from_seeded_start_finishes(seed):
    sim = NavigationSim(1, 100)
    sim.reset(RowRNG(np.random.default_rng(seed), 1))
    actions, _ = plan_lap(float(sim.state["pos"][0, 1]), float(sim.state["theta"][0]))
    rng = RowRNG(np.random.default_rng(seed), 1)
    last = len(actions) - 1
    ret, outcome, _ = run_episodes(sim, rng, lambda s, t: actions[min(t, last) :][:1])
    assert outcome[0] == GOAL
    assert ret[0] >= 35.0


def test_same_seed_gives_same_episode():
    a, b = (NavigationSim(5, 100, heading_noise_std=0.1) for _ in range(2))
    ra, rb = (RowRNG.from_seeds([3, 4, 5, 6, 7]) for _ in range(2))
    a.reset(ra)
    b.reset(rb)
    for t in range(6):
        acts = np.array([t % 4, 1, 2, 3, 0])
        a.step(acts, ra)
        b.step(acts, rb)
    np.testing.assert_array_equal(a.state["pos"], b.state["pos"])
    np.testing.assert_array_equal(a.state["theta"], b.state["theta"])


def test_row_of_a_batch_equals_a_batch_of_one_with_the_same_seed():
    seeds = [11, 12, 13]
    batch, rb = NavigationSim(3, 100, heading_noise_std=0.1), RowRNG.from_seeds(seeds)
    single, rs = NavigationSim(1, 100, heading_noise_std=0.1), RowRNG.from_seeds([seeds[1]])
    batch.reset(rb)
    single.reset(rs)
    for t in range(5):
        acts = np.array([(t + 1) % 4, t % 4, 3])
        batch.step(acts, rb)
        single.step(acts[1:2], rs)
        np.testing.assert_array_equal(batch.state["pos"][1], single.state["pos"][0])
        np.testing.assert_array_equal(batch.state["theta"][1], single.state["theta"][0])


def test_start_state_lies_in_the_specified_ranges():
    sim = NavigationSim(2000, 100)
    sim.reset(RowRNG(np.random.default_rng(0), 2000))
    assert (sim.state["pos"][:, 0] == 5.0).all()
    y = sim.state["pos"][:, 1]
    assert y.min() >= 0.75 and y.max() <= 1.75
    dev = np.abs(sim.state["theta"] - np.pi)
    assert dev.max() <= np.radians(15.0) + 1e-12


def test_driving_east_into_the_barrier_crashes_without_tunnelling():
    sim = NavigationSim(1, 100)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    place(sim, [BARRIER_X - 0.05, 1.25], 0.0)  # heading east, barrier 0.05 ahead
    res = sim.step(np.array([1]), RowRNG(np.random.default_rng(0), 1))
    assert res.outcome[0] == UNSAFE
    assert res.reward[0] == -100.0
    assert sim.state["pos"][0, 0] < BARRIER_X  # the car never ends up past the wall


def test_a_sub_step_segment_crossing_the_barrier_is_a_crash_even_between_end_points():
    x0, x1 = np.array([BARRIER_X - 0.01]), np.array([BARRIER_X + 0.01])
    y = np.array([1.0])
    crash, finish = substep_events(x0, y, x1, y)
    assert crash[0] and not finish[0]


def test_cutting_a_block_corner_between_sub_step_end_points_is_a_crash():
    # Both end points lie outside the block; the segment clips its corner (2.5, 2.5).
    crash, _ = substep_events(
        np.array([2.48]), np.array([2.55]), np.array([2.55]), np.array([2.48])
    )
    assert crash[0]


def test_crossing_the_finish_line_westward_is_a_goal_with_bonus():
    sim = NavigationSim(1, 100)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    place(sim, [6.9, 1.25], np.pi)
    res = sim.step(np.array([1]), RowRNG(np.random.default_rng(0), 1))
    assert res.outcome[0] == GOAL
    assert res.reward[0] == pytest.approx(101.0)  # +100 and a clockwise progress step


def test_crossing_the_finish_line_eastward_is_no_goal():
    sim = NavigationSim(1, 100)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    place(sim, [6.2, 1.25], 0.0)
    res = sim.step(np.array([1]), RowRNG(np.random.default_rng(0), 1))
    assert res.outcome[0] == RUNNING
    assert res.reward[0] == -1.0  # eastward in the bottom corridor is counter-clockwise


def test_one_step_moves_the_car_by_the_speed_when_it_drives_freely():
    sim = NavigationSim(1, 100)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    place(sim, [1.25, 5.0], np.pi / 2)  # left corridor, heading north
    start = sim.state["pos"].copy()
    sim.step(np.array([2]), RowRNG(np.random.default_rng(0), 1))
    chord = np.linalg.norm(sim.state["pos"] - start)
    assert 0.95 * SPEED < chord <= SPEED
    assert sim.state["theta"][0] == pytest.approx(np.pi / 2 + np.radians(15.0))


def test_episode_without_terminal_is_truncated_at_the_time_limit():
    sim = NavigationSim(1, 3)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    place(sim, [1.25, 3.0], np.pi / 2)  # room to drive north for 3 steps
    rng = RowRNG(np.random.default_rng(0), 1)
    outcomes = [sim.step(np.array([1 + t % 2]), rng).outcome[0] for t in range(3)]
    assert outcomes == [RUNNING, RUNNING, TIMEOUT]


def test_render_frame_and_draw_give_an_image():
    env = gym.make("safecli/Navigation-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    assert draw(ax, np.array([[5.0, 1.0], [4.0, 1.2]])) is ax
    plt.close(fig)
