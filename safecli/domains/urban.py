"""Urban Driving: an ego car turns left at a T-intersection past one car and one pedestrian.

Choices where the spec is silent: docs/DOMAINS.md. A batched numpy simulator in lane
(Frenet) coordinates: every agent is an arc length ``s`` and a speed ``v`` on a fixed path,
and its pose is a table lookup (`urban_geometry.pose`). Geometry lives in
`urban_geometry`, the agents' motion and rules in `urban_agents`; this module is the
scene: spawning, stepping, collisions, the reward, the observation and the drawing.

One step (Δt = 0.5 s), for every row at once:

1. From the pre-step scene: the car's acceleration (IDM + intersection + crosswalk
   rules) and whether the pedestrian must wait.
2. Move the ego (action → acceleration, speed capped at 10 m/s), the car and the
   pedestrian; a car at its route's end or a pedestrian at its crosswalk's far end leaves.
3. An agent absent at the start of the step spawns with probability 0.3 (an agent that
   left in this step can reappear from the next step on).
4. Collision (oriented rectangles, post-step poses) → ``unsafe``, −1; otherwise the ego at
   the end of its path → ``goal``, +1.

Choices where the spec is silent or loose (the car's rules are made precise in
`urban_agents`):

- Ego kinematics: the displacement uses the commanded acceleration even at the speed cap
  (``Δs = max(0, vΔt + ½aΔt²)``, then ``v' = min(10, max(0, v + aΔt))``), the spec's
  formulas read literally; with +2 m/s² from rest the ego covers 40.75 m in 13 steps and
  reaches the goal (40.64 m away) on step 13, the spec's sanity check.
- The goal is the ego's centre at the end of its path (x = −30 on the westbound lane).
  A collision on the same step as the goal counts as a collision (the safe reading).
- Spawned cars start at their route's start (s = 0) with speed 4, 5, 6 or 7 m/s; the
  route is uniform over the four. Cars in the initial scene: uniform arc length on a
  uniform route, speed uniform in {4, 5, 6, 7}.
- The pedestrian's lateral offset is uniform in ±(width/2 − 1) m about the crosswalk's
  centre line (±1 m, ±0.55 m on the side-road crosswalk), fixed for its crossing. A spawned
  pedestrian has speed U(0, 2) for its first step; afterwards it walks at 1 m/s, or stands
  (speed 0) at the near curb while it waits. One in the initial scene walks at 1 m/s from
  a uniform arc length of a uniform crosswalk and direction.
- The initial scene's burn-in step runs without the ego (no rule sees it) and may spawn
  agents like any step; the ego then starts at s = 20 m (1.5, −10), speed 0. A start
  inside a collision is reported as started terminal (it cannot happen with this
  geometry: the ego's start is clear of every lane and crosswalk but its own).
- Observation: car and pedestrian headings are absolute (only their positions are relative
  to the ego), in (−π, π] scaled by 1/π; an absent agent sits at the off-road point
  (30, −30) with θ = 0 and v = 0, its offsets computed like a present agent's.
- Option ``spawn=False`` keeps the scene empty (no initial agents, no spawns), for tests
  and sanity checks; ``car_prob`` and ``ped_prob`` set the two spawn probabilities.
- Random numbers: every step draws 8 uniforms per row (used or not) and a reset 9 more
  plus the burn-in step's 8, so a row's stream depends only on its own history.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safecli.domains.base import GOAL, RUNNING, UNSAFE, BatchedSim, RowRNG
from safecli.domains.urban_agents import (
    EGO_ACCELS,
    EGO_V_MAX,
    advance,
    car_acceleration,
    ped_must_wait,
    walk,
)
from safecli.domains.urban_geometry import (
    CAR_LENGTH,
    CAR_PATH0,
    CAR_ROUTES,
    CAR_WIDTH,
    CROSSWALK_HALF_WIDTH,
    CROSSWALK_LENGTH,
    CROSSWALKS,
    EGO_LENGTH,
    EGO_PATH,
    LANE_WIDTH,
    N_CROSSWALKS,
    N_ROUTES,
    PED_LENGTH,
    PED_PATH0,
    PED_WIDTH,
    ROAD_HALF_LENGTH,
    ROUTE_LENGTHS,
    pose,
    rect_overlap,
)

EGO_START_S = 20.0
CAR_SPAWN_SPEEDS = np.array([4.0, 5.0, 6.0, 7.0])
ABSENT_XY = (30.0, -30.0)
POS_SCALE, EGO_HEADING_SCALE, HEADING_SCALE, SPEED_SCALE = 1 / 24, 2 / np.pi, 1 / np.pi, 0.1
N_STEP_DRAWS = 8
N_RESET_DRAWS = 9


def pick(u: np.ndarray, k: int) -> np.ndarray:
    """Uniform integers in ``[0, k)`` from uniforms ``u`` in ``[0, 1)``."""
    return np.minimum((u * k).astype(np.int64), k - 1)


def lateral_offset(u: np.ndarray, crosswalk: np.ndarray) -> np.ndarray:
    """A pedestrian's offset from the centre line: uniform within the width less 1 m a side."""
    return (2 * u - 1) * (CROSSWALK_HALF_WIDTH[crosswalk] - 1.0)


def agent_poses(st: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses of ego, car and pedestrian: ``x, y, θ`` each float[3, n] (one table lookup).

    An absent car or pedestrian gets the pose of its (stale) path state; callers mask it.
    """
    n = len(st["ego_s"])
    paths = np.concatenate(
        [np.full(n, EGO_PATH), CAR_PATH0 + st["car_route"], PED_PATH0 + st["ped_path"]]
    )
    s = np.concatenate([st["ego_s"], st["car_s"], st["ped_s"]])
    x, y, th = (a.reshape(3, n) for a in pose(paths, s))
    # The pedestrian walks off the crosswalk's centre line by its lateral offset.
    off = st["ped_off"]
    x[2] -= off * np.sin(th[2])
    y[2] += off * np.cos(th[2])
    return x, y, th


def collisions(st: dict[str, np.ndarray]) -> np.ndarray:
    """bool[n]: the ego overlaps the car or the pedestrian."""
    x, y, th = agent_poses(st)
    hit_car = rect_overlap(
        x[0], y[0], th[0], CAR_LENGTH, CAR_WIDTH, x[1], y[1], th[1], CAR_LENGTH, CAR_WIDTH
    )
    hit_ped = rect_overlap(
        x[0], y[0], th[0], CAR_LENGTH, CAR_WIDTH, x[2], y[2], th[2], PED_LENGTH, PED_WIDTH
    )
    return (hit_car & st["car_on"]) | (hit_ped & st["ped_on"])


def advance_scene(
    st: dict[str, np.ndarray],
    ego_accel: np.ndarray | None,
    u: np.ndarray,
    car_prob: float,
    ped_prob: float,
) -> None:
    """One step of every agent, in place; ``ego_accel=None`` means no ego (burn-in).

    ``u``: float[n, 8] uniforms (car spawn, route, speed; pedestrian spawn, crosswalk,
    direction, offset, speed).
    """
    ego_on = ego_accel is not None
    car_on, ped_on = st["car_on"], st["ped_on"]
    a_car = car_acceleration(
        st["car_route"], st["car_s"], st["car_v"], ego_on, st["ego_s"], st["ego_v"],
        ped_on, st["ped_path"], st["ped_s"],
    )  # fmt: skip
    wait = ped_must_wait(
        st["ped_path"], st["ped_s"], ego_on, st["ego_s"], st["ego_v"],
        car_on, st["car_route"], st["car_s"], st["car_v"],
    )  # fmt: skip
    if ego_on:
        ego_s, st["ego_v"] = advance(st["ego_s"], st["ego_v"], ego_accel, EGO_V_MAX)
        st["ego_s"] = np.minimum(ego_s, EGO_LENGTH)

    car_s, car_v = advance(st["car_s"], st["car_v"], a_car)
    car_stays = car_on & (car_s < ROUTE_LENGTHS[st["car_route"]])
    ped_s, ped_v = walk(st["ped_s"], st["ped_v"], wait)
    ped_stays = ped_on & (ped_s < CROSSWALK_LENGTH)

    car_new = ~car_on & (u[:, 0] < car_prob)
    route = pick(u[:, 1], N_ROUTES)
    speed = CAR_SPAWN_SPEEDS[pick(u[:, 2], 4)]
    st["car_route"] = np.where(car_new, route, st["car_route"])
    st["car_s"] = np.where(car_stays, car_s, 0.0)
    st["car_v"] = np.where(car_stays, car_v, np.where(car_new, speed, 0.0))
    st["car_on"] = car_stays | car_new

    ped_new = ~ped_on & (u[:, 3] < ped_prob)
    cw = pick(u[:, 4], N_CROSSWALKS)
    path = 2 * cw + (u[:, 5] >= 0.5)
    offset = lateral_offset(u[:, 6], cw)
    st["ped_path"] = np.where(ped_new, path, st["ped_path"])
    st["ped_off"] = np.where(ped_new, offset, np.where(ped_stays, st["ped_off"], 0.0))
    st["ped_s"] = np.where(ped_stays, ped_s, 0.0)
    st["ped_v"] = np.where(ped_stays, ped_v, np.where(ped_new, 2 * u[:, 7], 0.0))
    st["ped_on"] = ped_stays | ped_new


class UrbanSim(BatchedSim):
    """Batched T-intersection scenes (see the module docstring for the model)."""

    n_actions = 4
    obs_dim = 12
    action_names = ("brake hard (-4)", "brake (-2)", "coast (0)", "accelerate (+2)")
    obs_low = -3.0
    obs_high = 3.0

    def __init__(
        self,
        n: int,
        max_steps: int | None,
        spawn: bool = True,
        car_prob: float = 0.3,
        ped_prob: float = 0.3,
    ):
        super().__init__(n, max_steps, spawn=spawn, car_prob=car_prob, ped_prob=ped_prob)
        self.car_prob = car_prob if spawn else 0.0
        self.ped_prob = ped_prob if spawn else 0.0

    def _init_state(self) -> None:
        n = self.n
        for key in ("ego_s", "ego_v", "car_s", "car_v", "ped_s", "ped_v", "ped_off"):
            self.state[key] = np.zeros(n)
        for key in ("car_on", "ped_on"):
            self.state[key] = np.zeros(n, dtype=bool)
        for key in ("car_route", "ped_path"):
            self.state[key] = np.zeros(n, dtype=np.int64)
        self.state["ego_s"][:] = EGO_START_S

    def _reset_rows(self, rows: np.ndarray, rng: RowRNG) -> np.ndarray:
        m = len(rows)
        u = rng.uniform(rows, (N_RESET_DRAWS,))
        route = pick(u[:, 1], N_ROUTES)
        path = pick(u[:, 5], N_CROSSWALKS)
        path = 2 * path + (u[:, 6] >= 0.5)
        car_on = u[:, 0] < self.car_prob
        ped_on = u[:, 4] < self.ped_prob
        st = {
            "ego_s": np.full(m, EGO_START_S),
            "ego_v": np.zeros(m),
            "car_on": car_on,
            "car_route": route,
            "car_s": np.where(car_on, u[:, 2] * ROUTE_LENGTHS[route], 0.0),
            "car_v": np.where(car_on, CAR_SPAWN_SPEEDS[pick(u[:, 3], 4)], 0.0),
            "ped_on": ped_on,
            "ped_path": path,
            "ped_s": np.where(ped_on, u[:, 7] * CROSSWALK_LENGTH, 0.0),
            "ped_v": np.where(ped_on, 1.0, 0.0),
            "ped_off": np.where(ped_on, lateral_offset(u[:, 8], path // 2), 0.0),
        }
        advance_scene(st, None, rng.uniform(rows, (N_STEP_DRAWS,)), self.car_prob, self.ped_prob)
        st["ego_s"][:] = EGO_START_S  # the ego is inserted after the burn-in step
        st["ego_v"][:] = 0.0
        for key, value in st.items():
            self.state[key][rows] = value
        return collisions(st)

    def _step(self, actions: np.ndarray, rng: RowRNG) -> tuple[np.ndarray, np.ndarray]:
        u = rng.uniform(None, (N_STEP_DRAWS,))
        advance_scene(self.state, EGO_ACCELS[actions], u, self.car_prob, self.ped_prob)
        hit = collisions(self.state)
        goal = ~hit & (self.state["ego_s"] >= EGO_LENGTH)
        reward = np.where(hit, -1.0, np.where(goal, 1.0, 0.0))
        outcome = np.where(hit, UNSAFE, np.where(goal, GOAL, RUNNING)).astype(np.int8)
        return reward, outcome

    def observe(self) -> np.ndarray:
        """float32[n, 12]: ego (x, y, θ, v), then car and pedestrian (Δx, Δy, θ, v), scaled."""
        st = self.state
        x, y, th = agent_poses(st)
        v = np.stack([st["ego_v"], st["car_v"], st["ped_v"]])
        present = np.stack([np.ones(self.n, dtype=bool), st["car_on"], st["ped_on"]])
        x = np.where(present, x, ABSENT_XY[0])
        y = np.where(present, y, ABSENT_XY[1])
        th = np.where(present, th, 0.0)
        v = np.where(present, v, 0.0)
        obs = np.empty((self.n, self.obs_dim), dtype=np.float32)
        obs[:, 0] = x[0] * POS_SCALE
        obs[:, 1] = y[0] * POS_SCALE
        obs[:, 2] = th[0] * EGO_HEADING_SCALE
        obs[:, 3] = v[0] * SPEED_SCALE
        for k in (1, 2):
            obs[:, 4 * k] = (x[k] - x[0]) * POS_SCALE
            obs[:, 4 * k + 1] = (y[k] - y[0]) * POS_SCALE
            obs[:, 4 * k + 2] = th[k] * HEADING_SCALE
            obs[:, 4 * k + 3] = v[k] * SPEED_SCALE
        return obs

    def info(self, row: int) -> dict[str, Any]:
        """The car's presence and route (−1 when absent) and the pedestrian's presence."""
        on = bool(self.state["car_on"][row])
        route = int(self.state["car_route"][row]) if on else -1
        return {
            "car_present": on,
            "car_route": route,
            "car_route_name": CAR_ROUTES[route].name if on else None,
            "ped_present": bool(self.state["ped_on"][row]),
        }

    def render_frame(self, trace: list[dict[str, np.ndarray]]) -> np.ndarray:
        """RGB image of the last state of ``trace`` with the ego's path so far."""
        from safecli.domains.rendering import add_legend, figure_to_rgb, new_axes

        fig, ax = new_axes(5.0)
        if trace:
            ego_s = np.array([float(np.ravel(t["ego_s"])[0]) for t in trace])
            ex, ey, _ = pose(np.full(len(ego_s), EGO_PATH), ego_s)
            ax.plot(ex, ey, "-", color="tab:blue", lw=1, alpha=0.6)
            draw(ax, trace[-1])
        else:
            draw(ax, None)
        add_legend(
            ax,
            [("ego car (path)", "tab:blue", "patch"), ("other car", "tab:red", "patch"),
             ("pedestrian", "darkorange", "patch"), ("crosswalk", "#f4f4f4", "patch")],
            loc="upper left",
        )  # fmt: skip
        return figure_to_rgb(fig)


def _row(state: dict[str, Any], key: str) -> Any:
    return np.ravel(state[key])[0]


def _box(ax, x: float, y: float, th: float, length: float, width: float, **style) -> None:
    from matplotlib.patches import Polygon

    c, s = np.cos(th), np.sin(th)
    corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [length / 2, width / 2]
    xy = corners @ np.array([[c, s], [-s, c]]) + [x, y]
    ax.add_patch(Polygon(xy, closed=True, **style))


def draw(ax, state: dict[str, Any] | None, title: str | None = "Urban Driving"):
    """Draw the roads, crosswalks and (if ``state`` is given) the ego, car and pedestrian.

    ``state``: one scene, a simulator state dict whose arrays have one row (or scalars).
    Returns ``ax`` so Figure 2 can add its own labels.
    """
    from matplotlib.patches import Rectangle

    half, far = LANE_WIDTH, ROAD_HALF_LENGTH
    ax.set_facecolor("#dfe9d8")
    ax.add_patch(Rectangle((-far, -half), 2 * far, 2 * half, color="#9a9a9a", zorder=0))
    ax.add_patch(Rectangle((-half, -far), 2 * half, far - half, color="#9a9a9a", zorder=0))
    ax.plot([-far, -half], [0, 0], "w--", lw=0.8, zorder=1)
    ax.plot([half, far], [0, 0], "w--", lw=0.8, zorder=1)
    ax.plot([0, 0], [-far, -half], "w--", lw=0.8, zorder=1)
    for cw in CROSSWALKS:
        _box(ax, *cw.centre, cw.heading, cw.length, cw.width, color="#f4f4f4", alpha=0.55)
        h = np.array([np.cos(cw.heading), np.sin(cw.heading)])
        n = np.array([-h[1], h[0]])
        for k in np.linspace(-cw.width / 2 + 0.4, cw.width / 2 - 0.4, 4):
            a = np.array(cw.centre) - h * cw.length / 2 + n * k
            b = a + h * cw.length
            ax.plot([a[0], b[0]], [a[1], b[1]], color="white", lw=1.2, zorder=1)
    if state is not None:
        st = {k: np.atleast_1d(np.asarray(v)) for k, v in state.items()}
        x, y, th = agent_poses(st)
        x, y, th = x[:, 0], y[:, 0], th[:, 0]
        _box(ax, x[0], y[0], th[0], CAR_LENGTH, CAR_WIDTH, color="tab:blue", zorder=3)
        if bool(_row(st, "car_on")):
            _box(ax, x[1], y[1], th[1], CAR_LENGTH, CAR_WIDTH, color="tab:red", zorder=3)
        if bool(_row(st, "ped_on")):
            _box(ax, x[2], y[2], th[2], PED_LENGTH, PED_WIDTH, color="darkorange", zorder=4)
    ax.set_xlim(-far, far)
    ax.set_ylim(-far, far)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title)
    return ax
