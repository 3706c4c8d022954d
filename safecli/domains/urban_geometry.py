"""Urban Driving geometry: the T-intersection's paths, crosswalks and rectangle collisions.

From the domain spec's "Roadway". Metres, x east, y north, headings in radians
(0 = east, π/2 = north). Every agent moves along a fixed path, so a pose is a table
lookup: each path is sampled at import at equal steps of at most `TABLE_STEP` metres
(its own step, so both ends are samples), and `pose(path, s)` interpolates linearly
between samples (headings are unwrapped along the path before sampling, so the
interpolation never jumps at ±π). The chord error is below 3e-5 m on the tightest arc.

Path indices (one table for all agents, so one lookup serves the whole scene):

- ``EGO_PATH`` (0): north on x = 1.5 from y = −30 to −4, left arc r 5.5 about (−4, −4),
  west on y = 1.5 to x = −30.
- ``CAR_PATH0 + r`` (1–4), car route r: 0 westbound straight, 1 westbound left turn
  (arc r 5.5 about (4, −4)) into the side road, 2 eastbound straight, 3 eastbound right
  turn (arc r 2.5 about (−4, −4)) into the side road.
- ``PED_PATH0 + 2k + d`` (5–10): crosswalk k (0: x = +6, 1: x = −6, 2: y = −5), walked
  in direction d (0: towards +y / +x, 1: the reverse), 14 m long.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DT = 0.5
LANE_WIDTH = 3.0
ROAD_HALF_LENGTH = 30.0
BOX_HALF = 6.0  # intersection box x ∈ [−6, 6]
SIDE_ROAD_END = -4.0  # the side-road lanes end (and their arcs begin) at y = −4
CAR_LENGTH, CAR_WIDTH = 4.0, 1.8
PED_LENGTH, PED_WIDTH = 1.0, 1.0
TABLE_STEP = 0.02  # metres between stored samples of each path


@dataclass(frozen=True)
class Line:
    start: tuple[float, float]
    end: tuple[float, float]

    @property
    def length(self) -> float:
        """Metres from start to end."""
        return float(np.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    def sample(self, u: np.ndarray) -> np.ndarray:
        """float[len(u), 3] poses at arc lengths ``u`` from the segment start."""
        (x0, y0), (x1, y1) = self.start, self.end
        f = u / self.length
        heading = np.arctan2(y1 - y0, x1 - x0)
        return np.stack([x0 + f * (x1 - x0), y0 + f * (y1 - y0), np.full_like(u, heading)], -1)


@dataclass(frozen=True)
class Arc:
    centre: tuple[float, float]
    radius: float
    angle0: float  # polar angle of the start point about the centre
    sweep: float  # signed: > 0 turns left (counter-clockwise), < 0 turns right

    @property
    def length(self) -> float:
        """Arc length in metres."""
        return abs(self.sweep) * self.radius

    def sample(self, u: np.ndarray) -> np.ndarray:
        """float[len(u), 3] poses at arc lengths ``u`` from the arc's start."""
        phi = self.angle0 + np.sign(self.sweep) * u / self.radius
        x = self.centre[0] + self.radius * np.cos(phi)
        y = self.centre[1] + self.radius * np.sin(phi)
        heading = phi + np.sign(self.sweep) * np.pi / 2
        return np.stack([x, y, heading], -1)


@dataclass(frozen=True)
class Path:
    name: str
    segments: tuple[Line | Arc, ...]

    @property
    def seg_lengths(self) -> np.ndarray:
        """Length of each segment, in order."""
        return np.array([seg.length for seg in self.segments])

    @property
    def length(self) -> float:
        """Total length in metres."""
        return float(self.seg_lengths.sum())

    def sample(self, s: np.ndarray) -> np.ndarray:
        """float[len(s), 3] poses ``(x, y, θ)`` at arc lengths ``s`` (θ unwrapped)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        ends = np.cumsum(self.seg_lengths)
        which = np.minimum(np.searchsorted(ends, s, side="right"), len(self.segments) - 1)
        out = np.empty((len(s), 3))
        for k, seg in enumerate(self.segments):
            sel = which == k
            out[sel] = seg.sample(s[sel] - (ends[k] - seg.length))
        out[:, 2] = np.unwrap(out[:, 2])
        return out

    def nodes(self, resolution: float) -> np.ndarray:
        """Grid positions: every ``resolution`` m from each segment start plus each segment
        end, the junctions counted once (the mask's lane grid)."""
        out, start = [0.0], 0.0
        for seg in self.segments:
            local = np.arange(resolution, seg.length, resolution)
            local = local[local < seg.length - 1e-6]
            out.extend(start + local)
            start += seg.length
            out.append(start)
        return np.array(out)


HALF = LANE_WIDTH / 2
EGO_ROUTE = Path(
    "ego",
    (
        Line((HALF, -ROAD_HALF_LENGTH), (HALF, SIDE_ROAD_END)),
        Arc((-4.0, -4.0), 5.5, 0.0, np.pi / 2),
        Line((-4.0, HALF), (-ROAD_HALF_LENGTH, HALF)),
    ),
)
CAR_ROUTES = (
    Path("westbound straight", (Line((ROAD_HALF_LENGTH, HALF), (-ROAD_HALF_LENGTH, HALF)),)),
    Path(
        "westbound left turn",
        (
            Line((ROAD_HALF_LENGTH, HALF), (4.0, HALF)),
            Arc((4.0, -4.0), 5.5, np.pi / 2, np.pi / 2),
            Line((-HALF, SIDE_ROAD_END), (-HALF, -ROAD_HALF_LENGTH)),
        ),
    ),
    Path("eastbound straight", (Line((-ROAD_HALF_LENGTH, -HALF), (ROAD_HALF_LENGTH, -HALF)),)),
    Path(
        "eastbound right turn",
        (
            Line((-ROAD_HALF_LENGTH, -HALF), (-4.0, -HALF)),
            Arc((-4.0, -4.0), 2.5, np.pi / 2, -np.pi / 2),
            Line((-HALF, SIDE_ROAD_END), (-HALF, -ROAD_HALF_LENGTH)),
        ),
    ),
)
WB_STRAIGHT, WB_LEFT, EB_STRAIGHT, EB_RIGHT = range(4)
N_ROUTES = len(CAR_ROUTES)


@dataclass(frozen=True)
class Crosswalk:
    centre: tuple[float, float]
    heading: float  # direction of its length (the +d walking direction)
    length: float
    width: float

    def path(self, reverse: bool) -> Path:
        """The centre line walked in the +heading direction, or the reverse."""
        c, h = np.array(self.centre), np.array([np.cos(self.heading), np.sin(self.heading)])
        a, b = c - h * self.length / 2, c + h * self.length / 2
        if reverse:
            a, b = b, a
        return Path("crosswalk", (Line(tuple(a), tuple(b)),))


CROSSWALK_LENGTH = 14.0
CROSSWALKS = (
    Crosswalk((BOX_HALF, 0.0), np.pi / 2, CROSSWALK_LENGTH, 4.0),
    Crosswalk((-BOX_HALF, 0.0), np.pi / 2, CROSSWALK_LENGTH, 4.0),
    Crosswalk((0.0, -5.0), 0.0, CROSSWALK_LENGTH, 3.1),
)
N_CROSSWALKS = len(CROSSWALKS)
N_PED_PATHS = 2 * N_CROSSWALKS
# Both crosswalks over the main road and the one over the side road cross a 6 m road
# centred on them, so the road part is s ∈ [4, 10] on every pedestrian path.
CURB_NEAR = (CROSSWALK_LENGTH - 2 * LANE_WIDTH) / 2
CURB_FAR = CROSSWALK_LENGTH - CURB_NEAR
CROSSWALK_HALF_WIDTH = np.array([cw.width / 2 for cw in CROSSWALKS])
CROSSWALK_XYH = np.array([[*cw.centre, cw.heading] for cw in CROSSWALKS])

EGO_PATH, CAR_PATH0, PED_PATH0 = 0, 1, 1 + N_ROUTES
PATHS: tuple[Path, ...] = (
    EGO_ROUTE,
    *CAR_ROUTES,
    *(CROSSWALKS[k].path(reverse=bool(d)) for k in range(N_CROSSWALKS) for d in range(2)),
)
PATH_LENGTHS = np.array([p.length for p in PATHS])
EGO_LENGTH = float(PATH_LENGTHS[EGO_PATH])
ROUTE_LENGTHS = PATH_LENGTHS[CAR_PATH0:PED_PATH0]


def _build_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    steps = PATH_LENGTHS / np.ceil(PATH_LENGTHS / TABLE_STEP)
    n = int(np.ceil(PATH_LENGTHS.max() / TABLE_STEP)) + 2
    tab = np.stack([p.sample(np.arange(n) * h) for p, h in zip(PATHS, steps, strict=True)])
    return tab[..., 0].ravel(), tab[..., 1].ravel(), tab[..., 2].ravel(), 1.0 / steps, n


_TX, _TY, _TH, _INV_STEP, _TN = _build_tables()  # beyond a path's end: its end pose


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Angles in (−π, π] (west is +π, not −π)."""
    return np.pi - np.mod(np.pi - theta, 2 * np.pi)


def pose(path: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x, y, θ)`` of points at arc length ``s`` along ``path`` (broadcast arrays).

    θ is in (−π, π]; ``s`` is clamped to the path.
    """
    path = np.asarray(path, dtype=np.int64)
    u = np.clip(np.asarray(s, dtype=np.float64), 0.0, None) * _INV_STEP[path]
    i = np.minimum(u.astype(np.int64), _TN - 2)
    f = np.minimum(u - i, 1.0)
    k = path * _TN + i
    g = 1.0 - f
    x = _TX[k] * g + _TX[k + 1] * f
    y = _TY[k] * g + _TY[k + 1] * f
    th = _TH[k] * g + _TH[k + 1] * f
    return x, y, wrap_angle(th)


def rect_overlap(
    ax: np.ndarray,
    ay: np.ndarray,
    ath: np.ndarray,
    a_len: float | np.ndarray,
    a_wid: float | np.ndarray,
    bx: np.ndarray,
    by: np.ndarray,
    bth: np.ndarray,
    b_len: float | np.ndarray,
    b_wid: float | np.ndarray,
) -> np.ndarray:
    """Whether oriented rectangles overlap (separating-axis test; touching counts).

    Rectangle = centre, heading of its length axis, length, width; arrays broadcast.
    """
    dx, dy = bx - ax, by - ay
    ca, sa, cb, sb = np.cos(ath), np.sin(ath), np.cos(bth), np.sin(bth)
    cos_ab = np.abs(ca * cb + sa * sb)  # |cos(θb − θa)|
    sin_ab = np.abs(ca * sb - sa * cb)
    ha, wa, hb, wb = a_len / 2, a_wid / 2, b_len / 2, b_wid / 2
    sep = np.abs(dx * ca + dy * sa) > ha + hb * cos_ab + wb * sin_ab
    sep |= np.abs(-dx * sa + dy * ca) > wa + hb * sin_ab + wb * cos_ab
    sep |= np.abs(dx * cb + dy * sb) > hb + ha * cos_ab + wa * sin_ab
    sep |= np.abs(-dx * sb + dy * cb) > wb + ha * sin_ab + wa * cos_ab
    return ~sep


def _crossing_intervals() -> np.ndarray:
    """float[5, 3, 2]: for the ego path and each car route, the arc-length interval in
    which its centre line lies on each crosswalk (NaN where it never does)."""
    out = np.full((PED_PATH0, N_CROSSWALKS, 2), np.nan)
    for p in range(PED_PATH0):
        s = np.arange(0.0, PATH_LENGTHS[p], TABLE_STEP / 2)
        x, y, _ = pose(np.full(len(s), p), s)
        for k, cw in enumerate(CROSSWALKS):
            h = cw.heading
            along = (x - cw.centre[0]) * np.cos(h) + (y - cw.centre[1]) * np.sin(h)
            across = -(x - cw.centre[0]) * np.sin(h) + (y - cw.centre[1]) * np.cos(h)
            inside = (np.abs(along) <= cw.length / 2) & (np.abs(across) <= cw.width / 2)
            if inside.any():
                out[p, k] = s[inside].min(), s[inside].max()
    return out


def _closest_approach(path: int, point: tuple[float, float]) -> float:
    s = np.arange(0.0, PATH_LENGTHS[path], TABLE_STEP)
    x, y, _ = pose(np.full(len(s), path), s)
    return float(s[np.argmin(np.hypot(x - point[0], y - point[1]))])


def _conflict_point(p: int, q: int) -> tuple[float, float]:
    """Arc lengths on paths ``p`` and ``q`` where their centre lines come closest."""
    sp = np.arange(0.0, PATH_LENGTHS[p], 0.05)
    sq = np.arange(0.0, PATH_LENGTHS[q], 0.05)
    xp, yp, _ = pose(np.full(len(sp), p), sp)
    xq, yq, _ = pose(np.full(len(sq), q), sq)
    d = np.hypot(xp[:, None] - xq[None], yp[:, None] - yq[None])
    i, j = np.unravel_index(np.argmin(d), d.shape)
    return float(sp[i]), float(sq[j])


# Derived facts the agents' rules use (computed once from the paths above).
CROSSING = _crossing_intervals()  # [path < PED_PATH0, crosswalk, (s_in, s_out)]
ROUTE_CROSSWALK_IN = CROSSING[CAR_PATH0:PED_PATH0, :, 0]  # [route, crosswalk] or NaN
EGO_CROSSWALK_IN = CROSSING[EGO_PATH, :, 0]
# Arc length on each route closest to the intersection centre (0, 0).
ROUTE_CENTRE_S = np.array([_closest_approach(CAR_PATH0 + r, (0.0, 0.0)) for r in range(4)])
# Where the ego's turn crosses the westbound left-turner's turn (ego arc length).
EGO_CONFLICT_S = _conflict_point(EGO_PATH, CAR_PATH0 + WB_LEFT)[0]
# The ego's last segment is the westbound lane: arc length of its start, and the offset
# that maps an ego arc length beyond it onto the westbound-straight route.
EGO_MERGE_S = float(EGO_ROUTE.seg_lengths[:2].sum())
EGO_TO_WB_STRAIGHT = (ROAD_HALF_LENGTH - EGO_ROUTE.segments[2].start[0]) - EGO_MERGE_S
