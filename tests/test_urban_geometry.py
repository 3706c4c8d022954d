"""Urban Driving geometry: path lookups, crosswalk crossings and rectangle collisions."""

from __future__ import annotations

import numpy as np
import pytest

from safecli.domains.urban_geometry import (
    CAR_PATH0,
    CROSSING,
    EB_RIGHT,
    EGO_CONFLICT_S,
    EGO_LENGTH,
    EGO_MERGE_S,
    EGO_PATH,
    EGO_ROUTE,
    EGO_TO_WB_STRAIGHT,
    PATH_LENGTHS,
    PATHS,
    PED_PATH0,
    ROUTE_CENTRE_S,
    WB_LEFT,
    WB_STRAIGHT,
    pose,
    rect_overlap,
)

R2 = 1 / np.sqrt(2)


def _pose(path: int, s: float) -> tuple[float, float, float]:
    x, y, th = pose(np.array([path]), np.array([s]))
    return float(x[0]), float(y[0]), float(th[0])


def test_ego_path_has_the_specified_length():
    assert pytest.approx(26 + 5.5 * np.pi / 2 + 26) == EGO_LENGTH


@pytest.mark.parametrize(
    ("path", "s", "expected"),
    [
        (EGO_PATH, 0.0, (1.5, -30.0, np.pi / 2)),
        (EGO_PATH, 20.0, (1.5, -10.0, np.pi / 2)),  # the ego's start
        (EGO_PATH, 26 + 5.5 * np.pi / 4, (-4 + 5.5 * R2, -4 + 5.5 * R2, 3 * np.pi / 4)),
        (EGO_PATH, EGO_LENGTH, (-30.0, 1.5, np.pi)),
        (CAR_PATH0 + WB_STRAIGHT, 30.0, (0.0, 1.5, np.pi)),
        (CAR_PATH0 + WB_LEFT, 26 + 5.5 * np.pi / 4, (4 - 5.5 * R2, -4 + 5.5 * R2, -3 * np.pi / 4)),
        (CAR_PATH0 + EB_RIGHT, 26 + 2.5 * np.pi / 4, (-4 + 2.5 * R2, -4 + 2.5 * R2, -np.pi / 4)),
        (CAR_PATH0 + EB_RIGHT, PATH_LENGTHS[CAR_PATH0 + EB_RIGHT], (-1.5, -30.0, -np.pi / 2)),
        (PED_PATH0 + 0, 7.0, (6.0, 0.0, np.pi / 2)),  # x = +6 crosswalk, walking north
        (PED_PATH0 + 5, 0.0, (7.0, -5.0, np.pi)),  # side-road crosswalk, walking west
    ],
)
def test_path_lookup_gives_known_poses_on_straights_and_arcs(path, s, expected):
    x, y, th = _pose(path, s)
    assert (x, y) == pytest.approx(expected[:2], abs=1e-4)
    assert np.cos(th - expected[2]) == pytest.approx(1.0, abs=1e-9)


def test_table_lookup_matches_exact_geometry_everywhere():
    rng = np.random.default_rng(0)
    for k, path in enumerate(PATHS):
        s = rng.uniform(0, path.length, 500)
        exact = path.sample(s)
        x, y, th = pose(np.full(len(s), k), s)
        assert np.abs(x - exact[:, 0]).max() < 1e-4
        assert np.abs(y - exact[:, 1]).max() < 1e-4
        assert np.abs(np.sin(th - exact[:, 2])).max() < 2e-3  # kinks at arc ends


def test_westbound_heading_is_plus_pi_not_minus_pi():
    _, _, th = _pose(CAR_PATH0 + WB_STRAIGHT, 10.0)
    assert th == pytest.approx(np.pi)


def test_ego_crosses_the_side_road_crosswalk_then_the_west_crosswalk_only():
    assert np.isnan(CROSSING[EGO_PATH, 0]).all()
    assert CROSSING[EGO_PATH, 2] == pytest.approx([23.45, 26.55], abs=0.02)
    assert CROSSING[EGO_PATH, 1] == pytest.approx([EGO_MERGE_S, EGO_MERGE_S + 4], abs=0.02)


def test_derived_points_of_the_intersection():
    assert ROUTE_CENTRE_S[WB_STRAIGHT] == pytest.approx(30.0, abs=0.02)
    x, y, _ = _pose(EGO_PATH, EGO_CONFLICT_S)  # where the two left turns cross
    assert (x, y) == pytest.approx((0.0, -0.225), abs=0.05)
    # Beyond the merge the ego's arc length maps onto the westbound-straight route.
    s = EGO_MERGE_S + 7.0
    assert _pose(EGO_PATH, s)[:2] == pytest.approx(
        _pose(CAR_PATH0 + WB_STRAIGHT, s + EGO_TO_WB_STRAIGHT)[:2]
    )


def test_lane_grid_has_nodes_at_segment_ends_once():
    nodes = EGO_ROUTE.nodes(2.0)
    assert len(nodes) == 32
    assert nodes[13] == 26.0 and nodes[18] == pytest.approx(EGO_MERGE_S)
    assert nodes[-1] == pytest.approx(EGO_LENGTH)
    assert (np.diff(nodes) > 0).all() and np.diff(nodes).max() <= 2.0 + 1e-9


def test_overlapping_rectangles_collide():
    assert rect_overlap(0.0, 0.0, 0.0, 4.0, 1.8, 1.0, 0.5, np.pi / 4, 4.0, 1.8)


def test_touching_rectangles_count_as_a_collision():
    assert rect_overlap(0.0, 0.0, 0.0, 4.0, 1.8, 4.0, 0.0, 0.0, 4.0, 1.8)  # end to end
    assert rect_overlap(0.0, 0.0, 0.0, 4.0, 1.8, 0.0, 1.8, 0.0, 4.0, 1.8)  # side by side


def test_separate_rectangles_do_not_collide():
    assert not rect_overlap(0.0, 0.0, 0.0, 4.0, 1.8, 4.01, 0.0, 0.0, 4.0, 1.8)
    assert not rect_overlap(0.0, 0.0, 0.0, 4.0, 1.8, 0.0, 3.0, 0.0, 4.0, 1.8)  # next lane


def test_rotated_rectangles_separated_only_along_an_oblique_axis():
    # Two thin 45° bars side by side: their bounding boxes overlap, the bars do not.
    assert not rect_overlap(0.0, 0.0, np.pi / 4, 4.0, 0.5, 1.0, -1.0, np.pi / 4, 4.0, 0.5)
    assert rect_overlap(0.0, 0.0, np.pi / 4, 4.0, 0.5, 0.3, -0.3, np.pi / 4, 4.0, 0.5)


def test_collision_test_broadcasts_over_arrays():
    x = np.array([0.0, 3.0, 5.0])
    hit = rect_overlap(x[:, None], 0.0, 0.0, 4.0, 1.8, x[None, :], 0.0, 0.0, 4.0, 1.8)
    assert hit.shape == (3, 3)
    assert hit.tolist() == [[True, True, False], [True, True, True], [False, True, True]]
