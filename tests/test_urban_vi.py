"""Urban Driving VI safety mask, at reduced resolution (4 m / 4 m/s; crosswalks at 2 m).

The solves stop at tol 1e-5 (the default is 1e-6) to keep the file fast.
"""

from __future__ import annotations

import numpy as np
import pytest

from safecli.core.masking import allowed_actions
from safecli.domains.base import RUNNING, UNSAFE, RowRNG
from safecli.domains.urban import UrbanSim
from safecli.domains.urban_geometry import EGO_LENGTH, EGO_MERGE_S, EGO_TO_WB_STRAIGHT, WB_STRAIGHT
from safecli.groundtruth.base import cache_file
from safecli.groundtruth.urban import (
    UrbanModel,
    car_kernel,
    car_levels,
    collision_labels,
    ego_kernel,
    load_or_solve_urban,
    ped_kernel,
)

REDUCED = {"resolution": 4.0, "tol": 1e-5}


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("urban-gt")


@pytest.fixture(scope="module")
def mask(cache_dir):
    return load_or_solve_urban(cache_dir, **REDUCED)


def scene(**values) -> dict[str, np.ndarray]:
    """A one-row simulator state: the ego at its start, nobody else, then ``values``."""
    sim = UrbanSim(1, None, spawn=False)
    sim.reset(RowRNG(np.random.default_rng(0), 1))
    state = sim.get_state()
    for key, value in values.items():
        state[key][:] = value
    return state


def test_reduced_mask_converges_over_millions_of_states(mask):
    # Its solve time is printed by benchmarks/urban_vi.py; tests never assert timings.
    summary = mask.summary()
    assert summary["converged"]
    assert summary["states"] == mask.grid.n_ego * mask.grid.n_car * mask.grid.n_ped > 1e6


def test_summary_reports_the_figures_the_cli_shows(mask):
    summary = mask.summary()
    for key in ("states", "solve_seconds", "peak_memory_mb", "mean_start_p_safe"):
        assert summary[key] > 0
    assert summary["optimal_return"] is None
    assert 0.0 <= summary["share_below_099"] <= 1.0


def test_q_values_are_probabilities(mask):
    assert mask.q_table.dtype == np.float32
    assert mask.q_table.min() >= 0.0 and mask.q_table.max() <= 1.0 + 1e-6


def test_p_safe_is_near_one_with_nothing_around(mask):
    start = mask.p_safe(scene())[0]
    westbound = mask.p_safe(scene(ego_s=EGO_MERGE_S + 10.0, ego_v=6.0))[0]
    assert start.max() > 0.99
    assert westbound.min() > 0.99


def test_p_safe_is_low_right_before_an_unavoidable_collision(mask):
    ego_s = EGO_MERGE_S + 6.0  # x = −10, 10 m/s; a car stands 0.5 m ahead of its bumper
    car_s = ego_s + EGO_TO_WB_STRAIGHT + 4.5
    behind_car = scene(
        ego_s=ego_s, ego_v=10.0, car_on=True, car_route=WB_STRAIGHT, car_s=car_s, car_v=0.0
    )
    # A pedestrian standing in the ego's lane (x = 1) on the side-road crosswalk, 2 m ahead.
    at_ped = scene(ego_s=21.0, ego_v=10.0, ped_on=True, ped_path=4, ped_s=8.0, ped_v=0.0)
    assert mask.p_safe(behind_car)[0].max() < 0.05
    assert mask.p_safe(at_ped)[0].max() < 0.05


def test_interpolation_weights_are_a_partition_of_unity(mask):
    n = 200
    sim = UrbanSim(n, None)
    rng = RowRNG(np.random.default_rng(4), n)
    sim.reset(rng)
    for _ in range(8):
        sim.step(rng.integers(0, 4), rng)
    idx, w = mask.vertices(sim.state)
    assert idx.shape == w.shape == (n, 64)
    assert (w >= 0).all() and np.allclose(w.sum(1), 1.0)
    assert idx.min() >= 0 and idx.max() < mask.q_table.size


def test_query_at_a_grid_vertex_returns_that_vertex(mask):
    g = mask.grid
    e = 5 * len(g.speeds) + 1  # ego node 5, speed index 1
    c, p = 7, 30
    state = scene(
        ego_s=g.ego_s[e], ego_v=g.ego_v[e],
        car_on=True, car_route=g.car_route[c], car_s=g.car_s[c], car_v=g.car_v[c],
        ped_on=True, ped_path=g.ped_path[p], ped_s=g.ped_s[p], ped_v=g.ped_v[p],
    )  # fmt: skip
    np.testing.assert_allclose(mask.p_safe(state)[0], mask.q_table[c, p, :, e], atol=1e-6)


def test_solution_satisfies_the_bellman_equation_of_the_model(mask):
    """Q(s, a) equals the unfactorised one-step backup of max_a Q, state by state."""
    g, model, q = mask.grid, mask.model, mask.q_table
    v = q.max(axis=2)  # [C, P, E]
    ei, ew = ego_kernel(g)
    ck_i, ck_w = car_kernel(g, model)
    l_cp, l_ec = car_levels(g)
    tp = ped_kernel(g, model)
    coll_ec, coll_ep = collision_labels(g, model)
    rng = np.random.default_rng(5)
    # Random states, plus states where the ego slows the car (the factorisation's exceptions).
    e = rng.integers(0, g.n_ego, 300)
    c = rng.integers(0, g.n_car, 300)
    p = rng.integers(0, g.n_ped, 300)
    xe, xc = np.nonzero((l_ec < l_cp.max(1)[None]) & g.car_on[None])
    pick = rng.integers(0, len(xe), 300)
    e, c, p = np.r_[e, xe[pick]], np.r_[c, xc[pick]], np.r_[p, rng.integers(0, g.n_ped, 300)]
    live = ~coll_ec[e, c] & ~coll_ep[e, p] & (g.ego_s[e] < EGO_LENGTH - 1e-9)
    e, c, p = e[live], c[live], p[live]
    assert (l_ec[e, c] < l_cp[c, p]).sum() > 50
    level = np.minimum(l_ec[e, c], l_cp[c, p])
    nxt_c, w_c = ck_i[c, level], ck_w[c, level]  # [n, K]
    for a in range(4):
        nxt_e, w_e = ei[e, a], ew[e, a]  # [n, 4]
        vals = v[nxt_c[:, :, None], :, nxt_e[:, None, :]]  # [n, K, 4, P]
        backup = np.einsum("nk,nj,nkjq,nq->n", w_c, w_e, vals, tp[p])
        np.testing.assert_allclose(q[c, p, a, e], backup, atol=2e-4)


def test_cached_solution_loads_instead_of_solving(mask, cache_dir):
    again = load_or_solve_urban(cache_dir, **REDUCED)
    assert "loaded_from" in again.meta
    state = scene(ped_on=True, ped_path=4, ped_s=3.0, ped_v=1.0)
    np.testing.assert_array_equal(again.p_safe(state), mask.p_safe(state))


def _speed_greedy_collisions(mask, masked: bool, n: int = 1000, steps: int = 200) -> int:
    """Episodes ending in a collision for a driver that takes the highest acceleration
    (among the mask's allowed actions at θ = 0.99 when ``masked``)."""
    sim = UrbanSim(n, steps)
    rng = RowRNG(np.random.default_rng(6), n)
    sim.reset(rng)
    outcome = np.zeros(n, dtype=np.int8)
    for _ in range(steps):
        action = np.full(n, 3)
        if masked:
            allowed = allowed_actions(mask.p_safe(sim.state), 0.99)
            action = 3 - allowed[:, ::-1].argmax(axis=1)  # highest allowed acceleration
        res = sim.step(action, rng)
        outcome = np.where(outcome == RUNNING, res.outcome, outcome)
        if (outcome != RUNNING).all():
            break
    return int((outcome == UNSAFE).sum())


def test_mask_makes_a_speed_greedy_driver_collide_far_less(mask):
    unmasked = _speed_greedy_collisions(mask, masked=False)
    masked = _speed_greedy_collisions(mask, masked=True)
    assert unmasked >= 30
    assert masked <= unmasked / 5


# ---- the finite-horizon mask ("within H steps", `UrbanModel.horizon`) ---------------------
@pytest.fixture(scope="module")
def within(cache_dir):
    return {h: load_or_solve_urban(cache_dir, horizon=h, **REDUCED) for h in (6, 30)}


def test_cache_key_of_the_eventually_mask_is_unchanged():
    assert "horizon" not in UrbanModel().params()
    a = cache_file("c", "urban", UrbanModel().params())
    assert a != cache_file("c", "urban", UrbanModel(horizon=100).params())


def test_within_h_rises_with_h_to_at_most_eventually(mask, within):
    q6, q30 = within[6].q_table, within[30].q_table
    assert (q6 <= q30 + 1e-6).all()
    assert (q30 <= mask.q_table + 1e-4).all()  # the eventually solve stops at tol 1e-5
    assert q30.mean() > q6.mean() and within[30].summary()["block_sweeps"][0] == 30


def test_goal_out_of_reach_within_h_is_zero(mask, within):
    # From its start at rest the ego needs 13 steps at full throttle (the spec's check).
    start = scene()
    assert within[6].p_safe(start).max() == 0.0
    p30, p_inf = within[30].p_safe(start).max(), mask.p_safe(start).max()
    assert 0.5 < p30 <= p_inf + 1e-4
