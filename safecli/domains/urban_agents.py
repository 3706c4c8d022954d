"""Urban Driving agents: longitudinal motion, the other car's driver model, the pedestrian.

From the domain spec's "Agents and motion". Every function here is vectorised and
broadcasts its array arguments, so the same code drives the batched simulator (arrays of
rows) and builds the value-iteration mask's model (arrays over grid states, e.g. car
states ``[C, 1]`` against pedestrian states ``[1, P]``).

Choices — the car's rules as implemented (the spec's words, made precise):

- IDM toward 6 m/s (a_max 1, comfortable braking 2, time headway 1.5 s, minimum gap 1 m,
  exponent 4). The ego is its leader only on the westbound straight route while the ego
  is on its final (westbound) segment ahead of the car; the gap is bumper to bumper.
- Right of way (routes westbound straight, eastbound straight, eastbound right turn):
  −9 m/s² while *engaged* — its arc length is at most 7.5 m before its closest approach to
  the intersection centre (0, 0) — and the ego's centre is within 5 m of the centre.
- Westbound left turn: while the ego's time to reach the conflict point of the two turns
  is under 3 s (0 while the ego is within a car length of it), it stops at the end of its
  lane, taken as the near edge of the x = +6 crosswalk (IDM toward a standing obstacle
  there). It counts as engaged, and stops yielding, once its front has passed that line.
- Crosswalks: while a pedestrian on a crosswalk of its route is on the road part or within
  2 m of it and has not reached the far curb, IDM toward a standing obstacle at the near
  edge of that crosswalk, unless its front is already past that edge.

The acceleration is the minimum of those that apply, clipped to [−9, 1]; the car's speed
is not capped (IDM keeps it near 6 m/s).

Choices — the pedestrian: it waits while it is not yet past the near curb (arc length
≤ 4 m on its path) and the ego or the car overlaps its crosswalk, or will reach it (its
front at the crosswalk's near edge along its own path) in 0–4.5 s. A waiting pedestrian
still walks up to the curb and stands there with speed 0; the step after the way clears
it walks on at 1 m/s. Vehicle TTCs here use the vehicle's current speed.
"""

from __future__ import annotations

import numpy as np

from safecli.domains.urban_geometry import (
    CAR_LENGTH,
    CAR_PATH0,
    CAR_WIDTH,
    CROSSWALK_HALF_WIDTH,
    CROSSWALK_LENGTH,
    CROSSWALK_XYH,
    CURB_FAR,
    CURB_NEAR,
    DT,
    EB_RIGHT,
    EB_STRAIGHT,
    EGO_CONFLICT_S,
    EGO_CROSSWALK_IN,
    EGO_MERGE_S,
    EGO_PATH,
    EGO_TO_WB_STRAIGHT,
    ROUTE_CENTRE_S,
    ROUTE_CROSSWALK_IN,
    WB_LEFT,
    WB_STRAIGHT,
    pose,
    rect_overlap,
)

# IDM and rule parameters (spec values).
IDM_A_MAX, IDM_B_COMF, IDM_B_MAX = 1.0, 2.0, 9.0
IDM_HEADWAY, IDM_MIN_GAP, IDM_DELTA, IDM_V0 = 1.5, 1.0, 4.0, 6.0
ENGAGED_DIST = 7.5
CENTRE_OCCUPIED_DIST = 5.0
YIELD_TTC = 3.0
PED_APPROACH = 2.0  # "about to enter": within this many metres of the near curb
PED_WAIT_TTC = 4.5
PED_WALK_SPEED = 1.0
EGO_ACCELS = np.array([-4.0, -2.0, 0.0, 2.0])
EGO_V_MAX = 10.0
_RIGHT_OF_WAY = np.array([r in (WB_STRAIGHT, EB_STRAIGHT, EB_RIGHT) for r in range(4)])


def advance(
    s: np.ndarray, v: np.ndarray, a: np.ndarray, v_max: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One longitudinal step: ``Δs = max(0, vΔt + ½aΔt²)``, ``v' = max(0, v + aΔt)``.

    ``v_max`` caps the new speed only; the displacement uses the commanded ``a`` as the
    spec's formula says (so the ego reaches the goal in 13 steps at +2 m/s²).
    """
    ds = np.maximum(0.0, v * DT + 0.5 * a * DT * DT)
    v_new = np.maximum(0.0, v + a * DT)
    if v_max is not None:
        v_new = np.minimum(v_new, v_max)
    return s + ds, v_new


def idm(v: np.ndarray, gap: np.ndarray | None = None, dv: np.ndarray | None = None) -> np.ndarray:
    """IDM acceleration; no ``gap`` means a free road. ``dv`` = own speed − leader speed."""
    free = IDM_A_MAX * (1.0 - (v / IDM_V0) ** IDM_DELTA)
    if gap is None:
        return free
    s_star = IDM_MIN_GAP + v * IDM_HEADWAY + v * dv / (2.0 * np.sqrt(IDM_A_MAX * IDM_B_COMF))
    s_star = np.maximum(s_star, 0.0)
    return free - IDM_A_MAX * (s_star / np.maximum(gap, 1e-3)) ** 2


def _stop_at(v: np.ndarray, gap: np.ndarray) -> np.ndarray:
    """IDM toward a standing obstacle ``gap`` metres ahead of the front bumper."""
    return idm(v, gap, v)


def ego_conflict_ttc(ego_s: np.ndarray, ego_v: np.ndarray) -> np.ndarray:
    """Seconds until the ego reaches the conflict point with the left-turner's turn.

    0 while the ego is within a car length of it, ∞ once past or when standing still.
    """
    ds = EGO_CONFLICT_S - ego_s
    occupying = np.abs(ds) <= CAR_LENGTH
    moving = (ds > CAR_LENGTH) & (ego_v > 0)
    ttc = np.where(moving, ds / np.maximum(ego_v, 1e-9), np.inf)
    return np.where(occupying, 0.0, ttc)


def ped_threatens_crosswalk(ped_on: np.ndarray, ped_s: np.ndarray) -> np.ndarray:
    """The pedestrian is on the road part of its crosswalk or about to step onto it."""
    return ped_on & (ped_s >= CURB_NEAR - PED_APPROACH) & (ped_s < CURB_FAR)


def car_acceleration(
    route: np.ndarray,
    s: np.ndarray,
    v: np.ndarray,
    ego_on: np.ndarray,
    ego_s: np.ndarray,
    ego_v: np.ndarray,
    ped_on: np.ndarray,
    ped_path: np.ndarray,
    ped_s: np.ndarray,
) -> np.ndarray:
    """The other car's acceleration (deterministic given the scene; see module docstring).

    ``route`` is the car's route 0–3 (any valid value where the car is absent: the result
    is then ignored); ``ped_path`` is the pedestrian's path 0–5 (``2·crosswalk +
    direction``, the path ``PED_PATH0 + ped_path`` of `urban_geometry`).
    """
    route = np.asarray(route, dtype=np.int64)
    front = s + CAR_LENGTH / 2
    a = idm(v)

    # IDM following the ego on the westbound lane.
    ego_on_route = ego_s + EGO_TO_WB_STRAIGHT
    follows = ego_on & (route == WB_STRAIGHT) & (ego_s >= EGO_MERGE_S) & (ego_on_route > s)
    if np.any(follows):
        gap = ego_on_route - s - CAR_LENGTH
        a = np.where(follows, np.minimum(a, idm(v, gap, v - ego_v)), a)

    # Intersection rule for right-of-way routes: brake hard if engaged and centre occupied.
    ex, ey, _ = pose(EGO_PATH, ego_s)
    occupied = ego_on & (np.hypot(ex, ey) < CENTRE_OCCUPIED_DIST)
    to_centre = ROUTE_CENTRE_S[route] - s
    engaged = (to_centre > 0) & (to_centre <= ENGAGED_DIST)
    a = np.where(_RIGHT_OF_WAY[route] & engaged & occupied, -IDM_B_MAX, a)

    # Left turn: yield to the ego at the near edge of the first crosswalk.
    line_gap = ROUTE_CROSSWALK_IN[WB_LEFT, 0] - front
    yields = (route == WB_LEFT) & (line_gap > 0) & ego_on
    yields = yields & (ego_conflict_ttc(ego_s, ego_v) < YIELD_TTC)
    if np.any(yields):
        a = np.where(yields, np.minimum(a, _stop_at(v, line_gap)), a)

    # Crosswalk rule.
    cw_in = ROUTE_CROSSWALK_IN[route, np.asarray(ped_path) // 2]
    cw_gap = np.where(np.isnan(cw_in), -1.0, cw_in - front)
    stops = ped_threatens_crosswalk(ped_on, ped_s) & (cw_gap > 0)
    if np.any(stops):
        a = np.where(stops, np.minimum(a, _stop_at(v, cw_gap)), a)
    return np.clip(a, -IDM_B_MAX, IDM_A_MAX)


def _vehicle_blocks(
    ped_cw: np.ndarray,
    path: np.ndarray,
    on: np.ndarray,
    s: np.ndarray,
    v: np.ndarray,
    crosswalk_in: np.ndarray,
) -> np.ndarray:
    """A vehicle is on crosswalk ``ped_cw`` or will reach it within 0–4.5 s."""
    x, y, th = pose(path, s)
    cx, cy, ch = CROSSWALK_XYH[ped_cw].T
    on_cw = rect_overlap(
        x,
        y,
        th,
        CAR_LENGTH,
        CAR_WIDTH,
        cx,
        cy,
        ch,
        CROSSWALK_LENGTH,
        2 * CROSSWALK_HALF_WIDTH[ped_cw],
    )
    gap = crosswalk_in - (s + CAR_LENGTH / 2)  # NaN where its path misses the crosswalk
    with np.errstate(invalid="ignore", divide="ignore"):
        ttc = np.where(v > 0, gap / v, np.inf)
    soon = (gap > 0) & (ttc > 0) & (ttc < PED_WAIT_TTC)
    return on & (on_cw | soon)


def ped_must_wait(
    ped_path: np.ndarray,
    ped_s: np.ndarray,
    ego_on: np.ndarray,
    ego_s: np.ndarray,
    ego_v: np.ndarray,
    car_on: np.ndarray,
    car_route: np.ndarray,
    car_s: np.ndarray,
    car_v: np.ndarray,
) -> np.ndarray:
    """The pedestrian is still before the road and a vehicle is on or nearing its crosswalk.

    ``ped_path`` is 0–5 (crosswalk = ``ped_path // 2``); only meaningful where present.
    """
    cw = np.asarray(ped_path) // 2
    before = ped_s <= CURB_NEAR  # a pedestrian held at the curb stands exactly there
    ego_block = _vehicle_blocks(cw, EGO_PATH, ego_on, ego_s, ego_v, EGO_CROSSWALK_IN[cw])
    car_in = ROUTE_CROSSWALK_IN[car_route, cw]
    car_block = _vehicle_blocks(cw, CAR_PATH0 + car_route, car_on, car_s, car_v, car_in)
    return before & (ego_block | car_block)


def walk(ped_s: np.ndarray, ped_v: np.ndarray, wait: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One pedestrian step: move at the current speed, then walk at 1 m/s; a waiting
    pedestrian goes no further than the near curb and stands there (speed 0)."""
    s_new = ped_s + ped_v * DT
    held = wait & (s_new >= CURB_NEAR)  # wait implies ped_s <= CURB_NEAR
    return np.where(held, CURB_NEAR, s_new), np.where(held, 0.0, PED_WALK_SPEED)
