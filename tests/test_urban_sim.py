"""Urban Driving simulator: the spec's sanity check, the contract, and the agents' rules."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safecli.domains  # noqa: F401  (registers the environments)
from safecli.domains.base import GOAL, RUNNING, UNSAFE, RowRNG
from safecli.domains.urban import ABSENT_XY, EGO_START_S, UrbanSim, agent_poses, draw
from safecli.domains.urban_agents import car_acceleration
from safecli.domains.urban_geometry import (
    CROSSWALK_LENGTH,
    CURB_NEAR,
    EB_STRAIGHT,
    EGO_LENGTH,
    EGO_MERGE_S,
    ROUTE_CROSSWALK_IN,
    WB_LEFT,
    WB_STRAIGHT,
)

ACCELERATE, COAST, BRAKE_HARD = 3, 2, 0


def empty_scene(n: int = 1, max_steps: int | None = 400) -> tuple[UrbanSim, RowRNG]:
    sim = UrbanSim(n, max_steps, spawn=False)
    rng = RowRNG(np.random.default_rng(0), n)
    sim.reset(rng)
    return sim, rng


def put_car(sim: UrbanSim, route: int, s: float, v: float) -> None:
    sim.state["car_on"][:] = True
    sim.state["car_route"][:] = route
    sim.state["car_s"][:] = s
    sim.state["car_v"][:] = v


def put_ped(sim: UrbanSim, path: int, s: float, v: float = 1.0, off: float = 0.0) -> None:
    sim.state["ped_on"][:] = True
    sim.state["ped_path"][:] = path
    sim.state["ped_s"][:] = s
    sim.state["ped_v"][:] = v
    sim.state["ped_off"][:] = off


def run(sim: UrbanSim, rng: RowRNG, action: int, steps: int) -> list[int]:
    """Outcomes of row 0, one per step, stopping at the first terminal one."""
    out = []
    for _ in range(steps):
        res = sim.step(np.full(sim.n, action), rng)
        out.append(int(res.outcome[0]))
        if res.done[0]:
            break
    return out


def test_full_throttle_reaches_the_goal_in_exactly_13_steps():
    sim, rng = empty_scene()
    rewards = []
    for _ in range(20):
        res = sim.step(np.array([ACCELERATE]), rng)
        rewards.append(float(res.reward[0]))
        if res.done[0]:
            break
    assert len(rewards) == 13
    assert res.outcome[0] == GOAL
    assert sim.state["ego_s"][0] == pytest.approx(EGO_LENGTH)
    ret = sum(0.95**t * r for t, r in enumerate(rewards))
    assert ret == pytest.approx(0.95**12)  # ≈ 0.54, the spec's sanity value


def test_ego_starts_at_rest_twenty_metres_along_its_path():
    sim, _ = empty_scene(5)
    assert (sim.state["ego_s"] == EGO_START_S).all() and (sim.state["ego_v"] == 0).all()
    x, y, _ = agent_poses(sim.state)
    assert np.allclose(x[0], 1.5) and np.allclose(y[0], -10.0)


def test_ego_speed_is_capped_at_ten():
    sim, rng = empty_scene()
    run(sim, rng, ACCELERATE, 11)
    assert sim.state["ego_v"][0] == 10.0


def test_gymnasium_env_checker_accepts_urban_driving():
    env = gym.make("safecli/UrbanDriving-v0")
    check_env(env.unwrapped, skip_render_check=True)


def _actions(t: int) -> int:
    return (t * 7 + t // 3) % 4


def test_single_env_reproduces_the_batch_row_with_the_same_seed():
    seeds = [11, 12, 13]
    sim = UrbanSim(3, 100)
    rng = RowRNG.from_seeds(seeds)
    sim.reset(rng)
    batch_obs, batch_rew, batch_done = [sim.observe()], [], []
    for t in range(100):
        res = sim.step(np.full(3, _actions(t)), rng)
        batch_obs.append(sim.observe())
        batch_rew.append(res.reward)
        batch_done.append(res.done)
    env = gym.make("safecli/UrbanDriving-v0")
    for row, seed in enumerate(seeds):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, batch_obs[0][row])
        for t in range(100):
            obs, rew, term, trunc, _ = env.step(_actions(t))
            np.testing.assert_array_equal(obs, batch_obs[t + 1][row])
            assert rew == batch_rew[t][row]
            assert (term or trunc) == batch_done[t][row]
            if term or trunc:
                break


def test_row_of_a_batch_equals_a_batch_of_one_with_the_same_seed():
    seeds = [5, 6, 7, 8]
    big = UrbanSim(4, 100)
    big_rng = RowRNG.from_seeds(seeds)
    big.reset(big_rng)
    one = UrbanSim(1, 100)
    one_rng = RowRNG.from_seeds([seeds[2]])
    one.reset(one_rng)
    for t in range(60):
        big.step(np.full(4, _actions(t)), big_rng)
        one.step(np.array([_actions(t)]), one_rng)
        for key, value in one.state.items():
            np.testing.assert_array_equal(value[0], big.state[key][2], err_msg=key)


def test_reckless_driver_collides_in_some_episodes():
    n = 500
    sim = UrbanSim(n, 100)
    rng = RowRNG(np.random.default_rng(1), n)
    sim.reset(rng)
    outcome = np.zeros(n, dtype=np.int8)
    for _ in range(20):
        res = sim.step(np.full(n, ACCELERATE), rng)
        outcome = np.where(outcome == RUNNING, res.outcome, outcome)
    assert (outcome == UNSAFE).mean() > 0.02
    assert (outcome == GOAL).mean() > 0.8


def test_no_collision_ever_happens_when_nothing_spawns():
    n = 200
    sim, _ = empty_scene(n)
    rng = RowRNG(np.random.default_rng(2), n)
    for _ in range(400):
        res = sim.step(rng.integers(0, 4), rng)
        assert not (res.outcome == UNSAFE).any()
        done = np.flatnonzero(res.done)
        if len(done):
            sim.reset(rng, done)
        assert not sim.state["car_on"].any() and not sim.state["ped_on"].any()


def test_info_exposes_the_car_route():
    env = gym.make("safecli/UrbanDriving-v0")
    for seed in range(40):
        _, info = env.reset(seed=seed)
        sim = env.unwrapped.sim
        if info["car_present"]:
            assert info["car_route"] == sim.state["car_route"][0] and 0 <= info["car_route"] < 4
        else:
            assert info["car_route"] == -1


def test_absent_agents_are_observed_at_a_fixed_off_road_point():
    sim, _ = empty_scene()
    obs = sim.observe()[0]
    assert obs.dtype == np.float32
    ego = np.array([1.5, -10.0]) / 24
    assert obs[:4] == pytest.approx([ego[0], ego[1], 1.0, 0.0])  # heading π/2 · 2/π
    rel = (np.array(ABSENT_XY) - [1.5, -10.0]) / 24
    for k in (4, 8):
        assert obs[k : k + 4] == pytest.approx([rel[0], rel[1], 0.0, 0.0])


def test_observations_stay_within_the_declared_bounds():
    n = 300
    sim = UrbanSim(n, 100)
    rng = RowRNG(np.random.default_rng(3), n)
    sim.reset(rng)
    for _ in range(60):
        res = sim.step(rng.integers(0, 4), rng)
        obs = sim.observe()
        assert (obs >= UrbanSim.obs_low).all() and (obs <= UrbanSim.obs_high).all()
        sim.reset(rng, np.flatnonzero(res.done))


def test_car_following_the_stopped_ego_stops_behind_it():
    sim, rng = empty_scene()
    sim.state["ego_s"][:] = EGO_MERGE_S + 16.0  # on the westbound lane, at rest
    put_car(sim, WB_STRAIGHT, 0.0, 7.0)
    outcomes = run(sim, rng, BRAKE_HARD, 60)
    assert UNSAFE not in outcomes
    gap = (sim.state["ego_s"][0] - 0.639) - sim.state["car_s"][0] - 4.0
    assert sim.state["car_v"][0] < 0.1 and 0.0 < gap < 3.0


def test_right_of_way_car_brakes_hard_when_the_ego_occupies_the_centre():
    centre_s = 26 + 5.5 * np.pi / 4  # the ego mid-turn, 0.16 m from the centre
    a = car_acceleration(EB_STRAIGHT, 25.0, 6.0, True, centre_s, 3.0, False, 0, 0.0)
    assert a == -9.0
    far = car_acceleration(EB_STRAIGHT, 25.0, 6.0, True, 10.0, 3.0, False, 0, 0.0)
    assert far > -1.0


def test_left_turner_yields_only_while_the_ego_is_about_to_cross():
    args = (WB_LEFT, 12.0, 6.0, True)
    yielding = car_acceleration(*args, 26.0, 5.0, False, 0, 0.0)  # ego 0.8 s away
    waiting_ego = car_acceleration(*args, 20.0, 0.0, False, 0, 0.0)  # ego standing still
    assert yielding < -1.0 and waiting_ego > -0.5


def test_car_stops_before_a_crosswalk_with_a_pedestrian_on_it():
    sim, rng = empty_scene()
    put_car(sim, WB_STRAIGHT, 0.0, 6.0)
    put_ped(sim, 0, CURB_NEAR + 1.0, v=0.0)  # on the x = +6 crosswalk's road part
    for _ in range(40):
        sim.state["ped_s"][:] = CURB_NEAR + 1.0  # hold it there
        sim.step(np.array([BRAKE_HARD]), rng)
    front = sim.state["car_s"][0] + 2.0
    assert sim.state["car_v"][0] < 0.1
    assert ROUTE_CROSSWALK_IN[WB_STRAIGHT, 0] - 3.0 < front <= ROUTE_CROSSWALK_IN[WB_STRAIGHT, 0]


def test_pedestrian_waits_at_the_curb_for_an_approaching_car_then_crosses():
    sim, rng = empty_scene()
    put_ped(sim, 0, CURB_NEAR - 0.5)  # the x = +6 crosswalk, walking north
    put_car(sim, WB_STRAIGHT, 15.0, 6.0)  # front 5 m before that crosswalk: TTC < 4.5 s
    sim.step(np.array([COAST]), rng)
    assert sim.state["ped_s"][0] == CURB_NEAR and sim.state["ped_v"][0] == 0.0
    on_road = []
    for _ in range(30):  # the car stops for it (it is about to enter), so it goes
        sim.step(np.array([BRAKE_HARD]), rng)
        on_road.append(bool(sim.state["ped_on"][0]) and sim.state["ped_s"][0] > CURB_NEAR)
    assert any(on_road)


def test_agents_leave_at_the_end_of_their_paths():
    sim, rng = empty_scene()
    put_car(sim, WB_LEFT, 60.0, 6.0)
    put_ped(sim, 3, CROSSWALK_LENGTH - 0.2)
    sim.step(np.array([COAST]), rng)
    assert not sim.state["car_on"][0] and not sim.state["ped_on"][0]


def test_render_frame_and_draw_give_an_image():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim, rng = empty_scene()
    put_car(sim, WB_STRAIGHT, 20.0, 6.0)
    put_ped(sim, 4, 3.0)
    trace = [sim.get_state()]
    sim.step(np.array([ACCELERATE]), rng)
    trace.append(sim.get_state())
    rgb = sim.render_frame(trace)
    assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3
    fig, ax = plt.subplots()
    assert draw(ax, trace[-1]) is ax
    assert len(ax.patches) > 5
    plt.close(fig)
