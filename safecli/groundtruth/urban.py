"""Urban Driving safety mask: value iteration on a discretised model (the "VI-DQN" mask).

From the domain spec's "Value-iteration safety mask". The safety MDP has γ = 1,
value 1 at the goal and 0 at a collision, so ``V(s) = max P(goal before collision)``; it
is solved from ``V = 0`` upwards (the least fixed point) and read by multilinear
interpolation over the three agents' grid vertices, ``p(a) = Σᵢ wᵢ Q(sᵢ, a)``.

Grid (``r`` = ``resolution``, 2 by default)
-------------------------------------------
- Ego: positions every r m from the start of each segment of its path plus each
  segment's end (junctions once) × speeds {0, r, 2r, …} ∪ {10}: 32 × 6 = 192 states at
  r = 2 (the original's 204 = 34 × 6 counts its per-lane nodes, the two junctions twice).
- Car: the same lane grid on each of the 4 routes (31 + 32 + 31 + 29 nodes) × the ego's
  speeds, plus "absent": 739 states.
- Pedestrian: positions every ``ped_resolution`` m (2: 0, 2, …, 14) on each of the 6
  (crosswalk, direction) paths × speeds {0, 1, 2}, plus "absent": 145 states; its lateral
  offset is not modelled.
- 192 × 739 × 145 = 20.6 M states × 4 actions (Q: 329 MB in float32), against the
  spec's ≈ 23.5 M for the original's lane grids. The tests' reduced variant, r = 4 with
  the crosswalks still at 2 m (a 4 m crosswalk grid jumps over a lane), has 72 × 265 ×
  145 = 2.8 M states and solves in seconds.

Model and choices (noisier than the simulator, as the spec says)
----------------------------------------------------------------
- Ego: the simulator's own kinematics for the action's acceleration (`urban_agents`).
- Car: the simulator's driver model (`urban_agents.car_acceleration`) evaluated at the
  grid state gives a nominal acceleration, rounded to a whole m/s² (the noise's own
  step); the applied acceleration is nominal − 1, nominal, nominal + 1, each w.p. 1/3
  (floored at −9), and its speed is capped at the grid's 10 m/s. An absent car is born
  w.p. 0.3 at the start of a uniform route, speed uniform in {6, 8, 10}; a car reaching
  its route's end leaves (and can be born again from the next step).
- Pedestrian: moves at its current speed, then draws its next speed uniformly from
  {0, 1, 2}; no waiting rule (the noise covers it). An absent pedestrian is born w.p. 0.3
  at the start of a uniform (crosswalk, direction) path with speed 1 or 2; one reaching
  the far end leaves. For collisions it is 1 m along its walking direction × 3 m across
  it, on the crosswalk's centre line: 3 m covers every lateral offset the simulator draws
  (±1 m, 1 m wide). (Inflating it along the walking direction instead let more
  collisions through in a 1 000-episode check on the reduced grid: 5 against 0.)
- Collisions (ego vs car, ego vs pedestrian, oriented rectangles) and the goal (ego at
  its path's end) are labels of the grid states; a collision beats the goal. Next states
  off the grid are interpolated onto it (bilinear per agent, clamped).
- Sweeps stop, per ego position (see below), when the largest change of ``V`` is below
  ``tol`` = 1e-6. Values climb monotonically from below, so a stopped solve errs on the
  safe side: on the reduced grid, against a solve run until float32 stops changing, the
  largest shortfall of Q was 2.6e-4 at tol 1e-6 and 1.1e-3 at tol 1e-5 (the tests' tol).

The factorisation
-----------------
With ``E``, ``C``, ``P`` the agents' kernels and ``l(e, c, p)`` the car's nominal
acceleration level, one backup is

    Q(e,c,p,a) = Σ_e' E(e'|e,a) Σ_c' C(c'|c, l(e,c,p)) Σ_p' P(p'|p) V(e',c',p').

The ego and the pedestrian move independently of everything else; the car's kernel
depends on the joint state only through ``l``. The car's rules split into a part that
ignores the ego (free IDM, crosswalk stops: ``l_cp(c, p)``) and a part that ignores the
pedestrian (following the ego, the intersection and left-turn rules: ``l_ec(e, c)``),
and ``l = min(l_ec, l_cp)`` (every rule lowers the acceleration; rounding is monotone).
So the backup is computed as

1. ``W = P ×_p V`` and ``U = C_{l_cp} ×_c W``: two sparse matrices over the (car,
   pedestrian) index, the car's kernel chosen per (c, p) by ``l_cp``;
2. ``Q = E ×_e U``: a dense matmul over the ego index;
3. for the "exception" pairs (e, c) where the ego slows the car below ``l_cp`` (9 271 of
   the 141 k pairs at r = 2, ≈ 6.5 %), the entries with ``l_ec(e, c) < l_cp(c, p)``
   recomputed from ``W`` with the kernel at ``l_ec`` (one sparse matrix whose rows are
   (pair, action) and whose columns are (next car, next ego)), written over step 2's;
4. ``V = max_a Q``, then 1 at goals and 0 at collisions.

Order of the sweeps: the ego never moves back along its path (``Δs ≥ 0``), so the states
with the ego at grid position ``i`` depend only on themselves and on positions ahead.
The solver therefore goes backwards from the goal, one ego position (all speeds, cars,
pedestrians) at a time, iterating that block from ``V = 0`` until its largest change is
below ``tol`` while the blocks ahead are already solved (block Gauss–Seidel: the same
fixed point as whole-grid sweeps). Most positions converge in a few dozen sweeps; only
where the ego may wait for a gap do they take longer, and a sweep there costs 1/32 of a
whole-grid sweep. ``summary()["block_sweeps"]`` lists the sweeps per position;
``sweep_equivalents`` is their total in whole-grid sweeps.

Arrays are laid out ``[car, ped, (action,) ego]`` (ego innermost) and held in float32 torch
tensors on the CPU; the only Python loops are over the ego's grid positions and over
sweeps, never over states. The cached solution holds ``Q[C, P, A, E]`` in float32;
terminal states hold their value (1 or 0) for every action.

Figures in `summary`: ``mean_start_p_safe`` and ``share_below_099`` are over 2 000
simulator start states (seed 0): the mean of ``max_a p(a)`` and the share with
``max_a p(a) < 0.99``. ``peak_memory_mb`` is the process's peak resident set size after the
solve (it includes whatever the process held before).
"""

from __future__ import annotations

import resource
import time
import warnings
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import torch

from safecli.domains.base import RowRNG
from safecli.domains.urban_agents import (
    EGO_ACCELS,
    IDM_B_MAX,
    advance,
    car_acceleration,
)
from safecli.domains.urban_geometry import (
    CAR_LENGTH,
    CAR_PATH0,
    CAR_ROUTES,
    CAR_WIDTH,
    CROSSWALK_LENGTH,
    DT,
    EGO_LENGTH,
    EGO_PATH,
    EGO_ROUTE,
    N_PED_PATHS,
    N_ROUTES,
    PATHS,
    PED_PATH0,
    ROUTE_LENGTHS,
    pose,
    rect_overlap,
)
from safecli.groundtruth import progress
from safecli.groundtruth.base import GroundTruth, cache_file, load_arrays, save_arrays

N_ACTIONS = len(EGO_ACCELS)
MODEL_VERSION = 1  # bump when the model or the solver changes, so old caches are ignored
LEVELS = np.arange(-9, 2)  # whole-m/s² nominal car accelerations (−9 … +1)


@dataclass(frozen=True)
class UrbanModel:
    """What defines one Urban Driving mask (and so its cache key)."""

    resolution: float = 2.0  # metres along paths and m/s for ego and car speeds
    ped_resolution: float = 2.0  # metres along the crosswalks
    v_max: float = 10.0
    car_noise: float = 1.0
    car_birth_prob: float = 0.3
    car_birth_speeds: tuple[float, ...] = (6.0, 8.0, 10.0)
    ped_speeds: tuple[float, ...] = (0.0, 1.0, 2.0)
    ped_birth_prob: float = 0.3
    ped_birth_speeds: tuple[float, ...] = (1.0, 2.0)
    ped_box: tuple[float, float] = (1.0, 3.0)  # (along walking direction, across)
    tol: float = 1e-6
    max_sweeps: int = 2000  # per ego position
    # None: P(goal *eventually*) (the paper's safety MDP). H: P(goal within H steps), the
    # "within the remaining horizon" semantics of `AlgoSettings.safety_horizon`.
    horizon: int | None = None

    def params(self) -> dict[str, Any]:
        """The cache key's contents: every field plus the model version (``horizon`` only
        when set, so the caches of the "eventually" masks keep their names)."""
        params = {**asdict(self), "version": MODEL_VERSION}
        if self.horizon is None:
            del params["horizon"]
        return params


def speed_grid(resolution: float, v_max: float) -> np.ndarray:
    """Speeds ``0, r, 2r, …`` below ``v_max``, then ``v_max``."""
    v = np.arange(0.0, v_max - 1e-9, resolution)
    return np.append(v, v_max)


def interp1(nodes: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clamped linear interpolation on sorted ``nodes``: (lower index, upper weight)."""
    x = np.clip(x, nodes[0], nodes[-1])
    i = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, len(nodes) - 2)
    f = (x - nodes[i]) / (nodes[i + 1] - nodes[i])
    return i, np.clip(f, 0.0, 1.0)


def _bilinear(i: np.ndarray, f: np.ndarray, j: np.ndarray, g: np.ndarray, nv: int):
    """Four (flat index, weight) pairs of a (position, speed) cell; index = i·nv + j."""
    idx = np.stack([i * nv + j, (i + 1) * nv + j, i * nv + j + 1, (i + 1) * nv + j + 1], -1)
    w = np.stack([(1 - f) * (1 - g), f * (1 - g), (1 - f) * g, f * g], -1)
    return idx, w


class UrbanGrid:
    """The three agents' grids and the vertex weights of continuous states."""

    def __init__(self, model: UrbanModel):
        r = model.resolution
        self.ego_nodes = EGO_ROUTE.nodes(r)
        self.speeds = speed_grid(r, model.v_max)
        self.route_nodes = [route.nodes(r) for route in CAR_ROUTES]
        self.ped_nodes = PATHS[PED_PATH0].nodes(model.ped_resolution)
        self.ped_speeds = np.asarray(model.ped_speeds, dtype=np.float64)
        nv, nvp = len(self.speeds), len(self.ped_speeds)
        self.n_ego = len(self.ego_nodes) * nv
        sizes = np.array([len(n) * nv for n in self.route_nodes])
        self.route_offset = 1 + np.concatenate([[0], np.cumsum(sizes)[:-1]])
        self.n_car = 1 + int(sizes.sum())
        self.ped_block = len(self.ped_nodes) * nvp
        self.n_ped = 1 + N_PED_PATHS * self.ped_block

        # What each grid index stands for (index 0 of car and pedestrian = absent).
        self.ego_s = np.repeat(self.ego_nodes, nv)
        self.ego_v = np.tile(self.speeds, len(self.ego_nodes))
        self.car_on = np.arange(self.n_car) > 0
        self.car_route = np.zeros(self.n_car, dtype=np.int64)
        self.car_s = np.zeros(self.n_car)
        self.car_v = np.zeros(self.n_car)
        for k, nodes in enumerate(self.route_nodes):
            sl = slice(self.route_offset[k], self.route_offset[k] + len(nodes) * nv)
            self.car_route[sl] = k
            self.car_s[sl] = np.repeat(nodes, nv)
            self.car_v[sl] = np.tile(self.speeds, len(nodes))
        self.ped_on = np.arange(self.n_ped) > 0
        q = np.arange(self.n_ped - 1)
        self.ped_path = np.concatenate([[0], q // self.ped_block])
        self.ped_s = np.concatenate([[0.0], self.ped_nodes[(q % self.ped_block) // nvp]])
        self.ped_v = np.concatenate([[0.0], self.ped_speeds[q % nvp]])

    @property
    def n_states(self) -> int:
        """Joint grid states (ego × car × pedestrian)."""
        return self.n_ego * self.n_car * self.n_ped

    def ego_vertices(self, s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(index, weight) float[..., 4] of ego states at arc length ``s``, speed ``v``."""
        i, f = interp1(self.ego_nodes, s)
        j, g = interp1(self.speeds, v)
        return _bilinear(i, f, j, g, len(self.speeds))

    def car_vertices(self, on, route, s, v) -> tuple[np.ndarray, np.ndarray]:
        """(index, weight) float[..., 4]; an absent car is index 0 with weight 1."""
        on, route, s, v = np.broadcast_arrays(on, route, s, v)
        idx = np.zeros((*s.shape, 4), dtype=np.int64)
        w = np.zeros((*s.shape, 4))
        w[..., 0] = 1.0
        j, g = interp1(self.speeds, v)
        for k, nodes in enumerate(self.route_nodes):
            sel = on & (route == k)
            if sel.any():
                i, f = interp1(nodes, s[sel])
                ki, kw = _bilinear(i, f, j[sel], g[sel], len(self.speeds))
                idx[sel], w[sel] = ki + self.route_offset[k], kw
        return idx, w

    def ped_vertices(self, on, path, s, v) -> tuple[np.ndarray, np.ndarray]:
        """(index, weight) float[..., 4]; an absent pedestrian is index 0 with weight 1."""
        on, path, s, v = np.broadcast_arrays(on, path, s, v)
        i, f = interp1(self.ped_nodes, s)
        j, g = interp1(self.ped_speeds, v)
        ki, kw = _bilinear(i, f, j, g, len(self.ped_speeds))
        ki = 1 + path[..., None] * self.ped_block + ki
        absent_w = np.array([1.0, 0.0, 0.0, 0.0])
        return np.where(on[..., None], ki, 0), np.where(on[..., None], kw, absent_w)


# ---- the model's kernels ---------------------------------------------------------------
def ego_kernel(grid: UrbanGrid) -> tuple[np.ndarray, np.ndarray]:
    """(next index, weight) int/float[E, A, 4]."""
    s, v = advance(grid.ego_s[:, None], grid.ego_v[:, None], EGO_ACCELS[None, :], grid.speeds[-1])
    return grid.ego_vertices(np.minimum(s, EGO_LENGTH), v)


def car_kernel(grid: UrbanGrid, model: UrbanModel) -> tuple[np.ndarray, np.ndarray]:
    """(next index, weight) int/float[C, L, K] per car state and nominal level.

    A present car: 3 noise outcomes × 4 vertices (12 entries); leaving is index 0 (absent).
    The absent state, the same at every level: its births (each route's start, each birth
    speed, interpolated onto the grid) and staying absent.
    """
    n_lv = len(LEVELS)
    noise = model.car_noise * np.array([-1.0, 0.0, 1.0])
    acc = np.maximum(LEVELS[:, None] + noise[None, :], -IDM_B_MAX)  # [L, 3]
    s0, v0 = grid.car_s[:, None, None], grid.car_v[:, None, None]
    s1, v1 = advance(s0, v0, acc[None], grid.speeds[-1])  # the grid's top speed caps it
    route = np.broadcast_to(grid.car_route[:, None, None], s1.shape)
    leaves = s1 >= ROUTE_LENGTHS[route]
    idx, w = grid.car_vertices(~leaves, route, s1, v1)  # leaving: index 0, weight 1
    idx = idx.reshape(grid.n_car, n_lv, 12)
    w = w.reshape(grid.n_car, n_lv, 12) / 3.0

    speeds = np.asarray(model.car_birth_speeds, dtype=np.float64)
    b_route = np.repeat(np.arange(N_ROUTES), len(speeds))
    bi, bw = grid.car_vertices(True, b_route, 0.0, np.tile(speeds, N_ROUTES))
    births, inverse = np.unique(bi.ravel(), return_inverse=True)
    birth_w = np.bincount(inverse, weights=bw.ravel()) * model.car_birth_prob / len(b_route)
    k = max(12, len(births) + 1)
    pad = k - 12
    idx = np.concatenate([idx, np.zeros((grid.n_car, n_lv, pad), dtype=np.int64)], -1)
    w = np.concatenate([w, np.zeros((grid.n_car, n_lv, pad))], -1)
    idx[0], w[0] = 0, 0.0
    idx[0, :, : len(births)] = births
    w[0, :, : len(births)] = birth_w
    w[0, :, len(births)] = 1.0 - model.car_birth_prob  # index 0: stays absent
    return idx, w


def ped_kernel(grid: UrbanGrid, model: UrbanModel) -> np.ndarray:
    """float[P, P]: the pedestrian's transition matrix (independent of the vehicles)."""
    n = grid.n_ped
    mat = np.zeros((n, n))
    nvp = len(grid.ped_speeds)
    s1 = grid.ped_s + grid.ped_v * DT
    leaves = grid.ped_on & (s1 >= CROSSWALK_LENGTH)
    for v_next in grid.ped_speeds:  # next speed uniform over the grid's speeds
        idx, w = grid.ped_vertices(grid.ped_on & ~leaves, grid.ped_path, s1, v_next)
        np.add.at(mat, (np.arange(n)[:, None], idx), w / nvp)
    mat[0] = 0.0
    mat[0, 0] = 1.0 - model.ped_birth_prob
    speeds = np.asarray(model.ped_birth_speeds)
    for path in range(N_PED_PATHS):
        for v in speeds:
            idx, w = grid.ped_vertices(True, path, 0.0, v)
            np.add.at(mat[0], idx, w * model.ped_birth_prob / (N_PED_PATHS * len(speeds)))
    return mat


def levels(acc: np.ndarray) -> np.ndarray:
    """Index into `LEVELS` of the nearest whole-m/s² acceleration."""
    return (np.clip(np.rint(acc), LEVELS[0], LEVELS[-1]) - LEVELS[0]).astype(np.int64)


def car_levels(grid: UrbanGrid) -> tuple[np.ndarray, np.ndarray]:
    """Nominal car levels: ``l_cp`` int[C, P] (no ego) and ``l_ec`` int[E, C] (no pedestrian)."""
    c = (grid.car_route[:, None], grid.car_s[:, None], grid.car_v[:, None])
    a_cp = car_acceleration(
        *c, False, 0.0, 0.0, grid.ped_on[None], grid.ped_path[None], grid.ped_s[None]
    )
    c = (grid.car_route[None], grid.car_s[None], grid.car_v[None])
    a_ec = car_acceleration(*c, True, grid.ego_s[:, None], grid.ego_v[:, None], False, 0, 0.0)
    l_cp = levels(np.broadcast_to(a_cp, (grid.n_car, grid.n_ped)))
    return l_cp, levels(np.broadcast_to(a_ec, (grid.n_ego, grid.n_car)))


def collision_labels(grid: UrbanGrid, model: UrbanModel) -> tuple[np.ndarray, np.ndarray]:
    """bool[E, C] ego–car and bool[E, P] ego–pedestrian overlaps at the grid poses."""
    ex, ey, eth = pose(EGO_PATH, grid.ego_s)
    cx, cy, cth = pose(CAR_PATH0 + grid.car_route, grid.car_s)
    px, py, pth = pose(PED_PATH0 + grid.ped_path, grid.ped_s)
    e = (ex[:, None], ey[:, None], eth[:, None], CAR_LENGTH, CAR_WIDTH)
    ec = rect_overlap(*e, cx[None], cy[None], cth[None], CAR_LENGTH, CAR_WIDTH)
    ep = rect_overlap(*e, px[None], py[None], pth[None], *model.ped_box)
    return ec & grid.car_on[None], ep & grid.ped_on[None]


# ---- the solver ------------------------------------------------------------------------
def _csr(rows, cols, vals, shape) -> torch.Tensor:
    """float32 CSR matrix from COO triplets; duplicate (row, column) entries are summed."""
    keep = vals != 0
    coo = torch.sparse_coo_tensor(
        torch.from_numpy(np.stack([rows[keep], cols[keep]])),
        torch.from_numpy(vals[keep].astype(np.float32)),
        shape,
        check_invariants=False,
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Sparse CSR tensor support is in beta")
        return coo.coalesce().to_sparse_csr()


@dataclass
class _Block:
    """What a sweep over the states with the ego at one grid position needs."""

    lo: int  # first ego index of the block (its J speeds follow)
    hi: int  # one past the last ego index the block's moves reach
    ego_self: torch.Tensor  # dense [J, A·J]: ego moves that stay at this position
    ego_ahead: torch.Tensor  # dense [hi − lo − J, A·J]: ego moves to positions ahead
    exc_self: torch.Tensor | None  # CSR [X·A, C'·J]: exception rows, next ego here
    exc_ahead: torch.Tensor | None  # CSR [X·A, C'·E]: exception rows, next ego ahead
    exc_src: torch.Tensor  # long: entries of the exception values (flat [X·A, P]) ...
    exc_dst: torch.Tensor  # long: ... and where they go in the block's Q (flat [C·P, A, J])


@dataclass
class _Operators:
    ped: torch.Tensor  # CSR [C·P, C·P]
    car: torch.Tensor  # CSR [C·P, C·P], kernel level l_cp(c, p)
    blocks: list[_Block]  # one per ego position
    exc_cars: torch.Tensor  # long[C']: the cars exception rows reach
    coll_ec: torch.Tensor  # bool[C, E]
    coll_ep: torch.Tensor  # bool[P, E]
    goal_e: np.ndarray  # bool[E]: ego at the goal
    n_exception_pairs: int

    def apply_terminal(self, x: torch.Tensor, lo: int, n_c: int, n_p: int) -> None:
        """In place on ``x`` [C·P, k, J] (ego indices lo … lo+J−1): 1 at the goal, then 0
        at collisions (a collision beats the goal)."""
        j = x.shape[2]
        if self.goal_e[lo : lo + j].any():
            x[:, :, torch.from_numpy(self.goal_e[lo : lo + j])] = 1.0
        x4 = x.view(n_c, n_p, x.shape[1], j)
        x4.masked_fill_(self.coll_ec[:, None, None, lo : lo + j], 0.0)
        x4.masked_fill_(self.coll_ep[None, :, None, lo : lo + j], 0.0)


def _ped_operator(grid: UrbanGrid, model: UrbanModel) -> torch.Tensor:
    """CSR [C·P, C·P]: the pedestrian's kernel on every car state's block."""
    n_c, n_p = grid.n_car, grid.n_ped
    tp = ped_kernel(grid, model)
    pr, pc = np.nonzero(tp)
    base = np.arange(n_c)[:, None] * n_p
    vals = np.broadcast_to(tp[pr, pc][None], (n_c, len(pr)))
    return _csr((base + pr).ravel(), (base + pc).ravel(), vals.ravel(), (n_c * n_p,) * 2)


def _car_operator(grid: UrbanGrid, kernel, l_cp: np.ndarray) -> torch.Tensor:
    """CSR [C·P, C·P]: the car's kernel at level ``l_cp(c, p)`` (the pedestrian stays)."""
    n_c, n_p = grid.n_car, grid.n_ped
    c = np.arange(n_c)[:, None]
    nxt, w = kernel[0][c, l_cp], kernel[1][c, l_cp]  # [C, P, K]
    p = np.arange(n_p)[None, :, None]
    rows = np.broadcast_to(c[..., None] * n_p + p, nxt.shape)
    return _csr(rows.ravel(), (nxt * n_p + p).ravel(), w.ravel(), (n_c * n_p,) * 2)


def _ego_matrix(grid: UrbanGrid) -> np.ndarray:
    """float32[E', A, E]: weight of the next ego state ``e'`` after action ``a`` from ``e``."""
    n_e = grid.n_ego
    nxt, w = ego_kernel(grid)  # [E, A, 4]
    out = np.zeros((n_e, N_ACTIONS, n_e), dtype=np.float32)
    np.add.at(out, (nxt, np.arange(N_ACTIONS)[None, :, None], np.arange(n_e)[:, None, None]), w)
    return out


def _block(grid, ego, exc, lo: int, l_cp: np.ndarray, n_cars: int) -> _Block:
    """The sweep data of the ego's grid position whose first index is ``lo``."""
    n_e, n_p, n_a, n_j = grid.n_ego, grid.n_ped, N_ACTIONS, len(grid.speeds)
    here = slice(lo, lo + n_j)
    reach = np.flatnonzero(ego[:, :, here].any(axis=(1, 2)))
    if reach.min() < lo:
        raise AssertionError("the ego kernel moves the ego backwards")
    hi = max(lo + n_j, int(np.ceil((reach.max() + 1) / n_j)) * n_j)
    ego_blk = ego[lo:hi, :, here].reshape(hi - lo, n_a * n_j)

    # Exception rows of this block, split by whether the ego's next vertex stays here.
    xe, xc, xl, car_col, car_w, ego_nxt, ego_w = exc
    sel = np.flatnonzero((xe >= lo) & (xe < lo + n_j))
    vals = ego_w[xe[sel]][..., None] * car_w[sel][:, None, None, :]  # [X, A, 4, K]
    cars = np.broadcast_to(car_col[sel][:, None, None, :], vals.shape)
    nxt = np.broadcast_to(ego_nxt[xe[sel]][..., None], vals.shape)
    rows = np.broadcast_to(np.arange(len(sel) * n_a).reshape(-1, n_a, 1, 1), vals.shape)
    st = nxt < lo + n_j
    shape = (len(sel) * n_a, n_cars * n_j)
    exc_self = _csr(rows[st], cars[st] * n_j + nxt[st] - lo, vals[st], shape)
    shape = (len(sel) * n_a, n_cars * n_e)
    exc_ahead = _csr(rows[~st], cars[~st] * n_e + nxt[~st], vals[~st], shape)
    # The exception's value replaces the base one where l_ec(e, c) < l_cp(c, p).
    x, p = np.nonzero(xl[sel][:, None] < l_cp[xc[sel]])
    a = np.arange(n_a)
    src = (x[:, None] * n_a + a) * n_p + p[:, None]
    dst = ((xc[sel][x] * n_p + p)[:, None] * n_a + a) * n_j + (xe[sel][x] - lo)[:, None]
    return _Block(
        lo=lo,
        hi=hi,
        ego_self=torch.from_numpy(ego_blk[:n_j].copy()),
        ego_ahead=torch.from_numpy(ego_blk[n_j:].copy()),
        exc_self=exc_self if len(sel) else None,
        exc_ahead=exc_ahead if len(sel) else None,
        exc_src=torch.from_numpy(src.ravel()),
        exc_dst=torch.from_numpy(dst.ravel()),
    )


def build_operators(grid: UrbanGrid, model: UrbanModel) -> _Operators:
    """Every matrix and label the sweeps need (vectorised numpy, then torch)."""
    kernel = car_kernel(grid, model)  # [C, L, K] next car states and weights
    l_cp, l_ec = car_levels(grid)
    ego = _ego_matrix(grid)
    ego_nxt, ego_w = ego_kernel(grid)

    # Exceptions: (e, c) where the ego lowers the car's level below some l_cp(c, ·).
    xe, xc = np.nonzero((l_ec < l_cp.max(axis=1)[None]) & grid.car_on[None])
    xl = l_ec[xe, xc]
    car_nxt, car_w = kernel[0][xc, xl], kernel[1][xc, xl]  # [X, K]
    cars, car_col = np.unique(car_nxt, return_inverse=True)  # the cars they reach
    exc = (xe, xc, xl, car_col.reshape(car_nxt.shape), car_w, ego_nxt, ego_w)
    n_j = len(grid.speeds)
    blocks = [_block(grid, ego, exc, lo, l_cp, len(cars)) for lo in range(0, grid.n_ego, n_j)]

    coll_ec, coll_ep = collision_labels(grid, model)
    return _Operators(
        ped=_ped_operator(grid, model),
        car=_car_operator(grid, kernel, l_cp),
        blocks=blocks,
        exc_cars=torch.from_numpy(cars),
        coll_ec=torch.from_numpy(np.ascontiguousarray(coll_ec.T)),
        coll_ep=torch.from_numpy(np.ascontiguousarray(coll_ep.T)),
        goal_e=grid.ego_s >= EGO_LENGTH - 1e-9,
        n_exception_pairs=len(xe),
    )


def value_iteration(
    grid: UrbanGrid, ops: _Operators, tol: float, max_sweeps: int
) -> tuple[torch.Tensor, list[int], float]:
    """Value iteration, ego position by ego position from the goal backwards.

    The ego never moves back along its path, so the states with the ego at one position
    depend only on themselves and on positions ahead: each block of them is iterated from
    ``V = 0`` until ``max |ΔV| < tol`` (Jacobi sweeps within the block) with the blocks
    ahead already solved — the same fixed point as whole-grid sweeps, for a fraction of
    the work. Returns (Q[C, P, A, E], sweeps per block, largest final Δ).
    """
    n_e, n_c, n_p, n_a = grid.n_ego, grid.n_car, grid.n_ped, N_ACTIONS
    n_j = len(grid.speeds)
    cp = n_c * n_p
    w_all = torch.zeros(cp, n_e)  # pedestrian-propagated V of the solved blocks
    u_all = torch.zeros(cp, n_e)  # car- and pedestrian-propagated V of the solved blocks
    q_all = torch.empty(cp, n_a, n_e)
    sweeps, worst = [], 0.0
    for k, blk in enumerate(reversed(ops.blocks)):
        progress.report("urban", k, len(ops.blocks))
        lo, here = blk.lo, slice(blk.lo, blk.lo + n_j)
        q_ahead = torch.zeros(cp, n_a * n_j)
        if blk.hi > lo + n_j:
            q_ahead = torch.mm(u_all[:, lo + n_j : blk.hi], blk.ego_ahead)
        exc_ahead = None
        if blk.exc_ahead is not None:
            wt = w_all.view(n_c, n_p, n_e)[ops.exc_cars].transpose(1, 2).reshape(-1, n_p)
            exc_ahead = torch.sparse.mm(blk.exc_ahead, wt).view(-1)
        v = torch.zeros(cp, n_j)
        ops.apply_terminal(v.view(cp, 1, n_j), lo, n_c, n_p)
        delta, n = float("inf"), 0
        while delta >= tol and n < max_sweeps:
            n += 1
            w = torch.sparse.mm(ops.ped, v)  # pedestrian moves
            u = torch.sparse.mm(ops.car, w)  # car moves at level l_cp
            q = torch.addmm(q_ahead, u, blk.ego_self)  # ego moves, every action
            if exc_ahead is not None:  # the (e, c) where the ego slows the car further
                wt = w.view(n_c, n_p, n_j)[ops.exc_cars].transpose(1, 2).reshape(-1, n_p)
                vals = exc_ahead + torch.sparse.mm(blk.exc_self, wt).view(-1)
                q.view(-1)[blk.exc_dst] = vals[blk.exc_src]
            q = q.view(cp, n_a, n_j)
            v_new = torch.maximum(torch.maximum(q[:, 0], q[:, 1]), q[:, 2])
            for a in range(3, n_a):
                torch.maximum(v_new, q[:, a], out=v_new)
            ops.apply_terminal(v_new.view(cp, 1, n_j), lo, n_c, n_p)
            delta = float((v_new - v).abs().max())
            v = v_new
        sweeps.append(n)
        worst = max(worst, delta)
        ops.apply_terminal(q, lo, n_c, n_p)  # terminal states answer their own value
        q_all[:, :, here] = q
        w_all[:, here] = torch.sparse.mm(ops.ped, v)
        u_all[:, here] = torch.sparse.mm(ops.car, w_all[:, here])
    progress.report("urban", len(ops.blocks), len(ops.blocks))
    return q_all.view(n_c, n_p, n_a, n_e), sweeps[::-1], worst


def finite_horizon_iteration(grid: UrbanGrid, ops: _Operators, horizon: int) -> torch.Tensor:
    """``Q_H[C, P, A, E]``: the probability of reaching the goal within ``horizon`` steps.

    ``V_0`` is 1 at goals and 0 elsewhere; ``V_h = max_a Q_h`` with ``Q_h`` one backup of
    ``V_{h−1}`` over the whole grid (Jacobi). Position-by-position solving does not apply:
    a state's value at h depends on its own block at h − 1, not on a fixed point. The same
    operators as `value_iteration`, so ``Q_H`` rises to its fixed point as H grows.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    n_e, n_c, n_p, n_a = grid.n_ego, grid.n_car, grid.n_ped, N_ACTIONS
    n_j = len(grid.speeds)
    cp = n_c * n_p
    v = torch.zeros(cp, n_e)
    for blk in ops.blocks:
        ops.apply_terminal(v[:, blk.lo : blk.lo + n_j].view(cp, 1, n_j), blk.lo, n_c, n_p)
    q_all = torch.empty(cp, n_a, n_e)
    for _ in range(horizon):
        w_all = torch.sparse.mm(ops.ped, v)  # pedestrian moves
        u_all = torch.sparse.mm(ops.car, w_all)  # car moves at level l_cp
        wt_all = w_all.view(n_c, n_p, n_e)[ops.exc_cars].transpose(1, 2).reshape(-1, n_p)
        v_new = torch.empty_like(v)
        for blk in ops.blocks:
            lo, here = blk.lo, slice(blk.lo, blk.lo + n_j)
            q = torch.mm(u_all[:, here], blk.ego_self)
            if blk.hi > lo + n_j:
                q.add_(torch.mm(u_all[:, lo + n_j : blk.hi], blk.ego_ahead))
            if blk.exc_ahead is not None:  # the (e, c) where the ego slows the car further
                w = w_all[:, here].contiguous()
                wt = w.view(n_c, n_p, n_j)[ops.exc_cars].transpose(1, 2).reshape(-1, n_p)
                vals = torch.sparse.mm(blk.exc_ahead, wt_all).view(-1)
                vals += torch.sparse.mm(blk.exc_self, wt).view(-1)
                q.view(-1)[blk.exc_dst] = vals[blk.exc_src]
            q = q.view(cp, n_a, n_j)
            ops.apply_terminal(q, lo, n_c, n_p)  # terminal states answer their own value
            q_all[:, :, here] = q
            v_new[:, here] = q.max(1).values
        v = v_new
    return q_all.view(n_c, n_p, n_a, n_e)


# ---- the solution ----------------------------------------------------------------------
class UrbanVIMask(GroundTruth):
    """Solved Urban Driving mask: ``P_safe`` by multilinear interpolation of ``Q``."""

    domain = "urban"
    n_actions = N_ACTIONS

    def __init__(self, model: UrbanModel, q: np.ndarray, meta: dict[str, Any]):
        self.model = model
        self.grid = UrbanGrid(model)
        expected = (self.grid.n_car, self.grid.n_ped, N_ACTIONS, self.grid.n_ego)
        if q.shape != expected:
            raise ValueError(f"Q has shape {q.shape}, the grid needs {expected}")
        self.q_table = q  # float32[C, P, A, E]
        self._flat = q.reshape(-1)
        self.meta = meta

    def vertices(self, state: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Flat indices int[n, 64] (action 0) and weights float[n, 64] of a state's vertices."""
        g = self.grid
        ei, ew = g.ego_vertices(state["ego_s"], state["ego_v"])
        ci, cw = g.car_vertices(state["car_on"], state["car_route"], state["car_s"], state["car_v"])
        pi, pw = g.ped_vertices(state["ped_on"], state["ped_path"], state["ped_s"], state["ped_v"])
        n_a, n_e = N_ACTIONS, g.n_ego
        base = (ci[:, :, None] * g.n_ped + pi[:, None, :]) * (n_a * n_e)  # [n, 4, 4]
        idx = base[:, :, :, None] + ei[:, None, None, :]
        w = cw[:, :, None, None] * pw[:, None, :, None] * ew[:, None, None, :]
        return idx.reshape(len(idx), -1), w.reshape(len(w), -1)

    def p_safe(self, state: dict[str, np.ndarray]) -> np.ndarray:
        """float[n, 4]: ``Σᵢ wᵢ Q(sᵢ, a)`` over the 64 grid vertices of each state."""
        idx, w = self.vertices(state)
        n_e = self.grid.n_ego
        out = np.stack([(self._flat[idx + a * n_e] * w).sum(1) for a in range(N_ACTIONS)], 1)
        return np.clip(out, 0.0, 1.0)

    @cached_property
    def _start_p(self) -> np.ndarray:
        from safecli.domains.urban import UrbanSim

        n = 2000
        sim = UrbanSim(n, None)
        sim.reset(RowRNG(np.random.default_rng(0), n))
        return self.p_safe(sim.state).max(axis=1)

    def summary(self) -> dict[str, Any]:
        """Solve figures (states, sweeps, seconds, memory) and start-state figures."""
        p = self._start_p
        return {
            **self.meta.get("summary", {}),
            "optimal_return": None,
            "mean_start_p_safe": float(p.mean()),
            "share_below_099": float((p < 0.99).mean()),
            "start_estimate": "2000 simulator starts, seed 0",
        }


def solve_urban(threads: int = 1, **params: Any) -> UrbanVIMask:
    """Build the model and run value iteration (no cache). ``params``: `UrbanModel`.

    ``threads``: torch CPU threads during the solve (restored afterwards). One is the
    default: the block sweeps are many small operations, and on a shared machine a second
    thread slows them down several-fold.
    """
    model = UrbanModel(**params)
    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        t0 = time.perf_counter()
        grid = UrbanGrid(model)
        ops = build_operators(grid, model)
        t_build = time.perf_counter() - t0
        if model.horizon is None:
            q, sweeps, delta = value_iteration(grid, ops, model.tol, model.max_sweeps)
        else:  # exactly H whole-grid sweeps: nothing to converge
            q = finite_horizon_iteration(grid, ops, model.horizon)
            sweeps, delta = [model.horizon] * len(ops.blocks), 0.0
        n_pos = len(sweeps)
        solve_seconds = time.perf_counter() - t0
    finally:
        torch.set_num_threads(old_threads)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    meta: dict[str, Any] = {
        "params": model.params(),
        "summary": {
            "states": grid.n_states,
            "ego_states": grid.n_ego,
            "car_states": grid.n_car,
            "ped_states": grid.n_ped,
            "exception_pairs": ops.n_exception_pairs,
            "block_sweeps": sweeps,
            "sweep_equivalents": sum(sweeps) / n_pos,
            "max_block_sweeps": max(sweeps),
            "final_delta": delta,
            "converged": delta < model.tol,
            "build_seconds": t_build,
            "solve_seconds": solve_seconds,
            "peak_memory_mb": peak_mb,
        },
    }
    return UrbanVIMask(model, q.numpy(), meta)


def urban_cache_path(cache_dir: str | Path, resolution: float = 2.0, **params: Any) -> Path:
    """Where `load_or_solve_urban` keeps the mask of these parameters."""
    return cache_file(cache_dir, "urban", UrbanModel(resolution=resolution, **params).params())


def load_or_solve_urban(
    cache_dir: str | Path = "results",
    resolution: float = 2.0,
    threads: int = 1,
    **params: Any,
) -> UrbanVIMask:
    """The mask from ``<cache_dir>/groundtruth/``, solving and caching it if absent.

    ``threads`` (torch CPU threads for the solve) does not change the solution and is not
    part of the cache key; ``params`` are `UrbanModel` fields. The full mask (r = 2) takes
    well under a minute and about 1 GB here; ``resolution=4.0`` is the tests' variant.
    """
    model = UrbanModel(resolution=resolution, **params)
    path = cache_file(cache_dir, "urban", model.params())
    if path.exists():
        arrays, meta = load_arrays(path)
        meta["loaded_from"] = str(path)
        return UrbanVIMask(model, arrays["q"], meta)
    sol = solve_urban(threads=threads, resolution=resolution, **params)
    save_arrays(path, {"q": sol.q_table}, sol.meta)
    return sol
