"""Continuum World ground truth: grid value iteration with multilinear interpolation.

From the domain spec's "Ground truth by value iteration". Values live on a
``grid × grid`` lattice over ``[0, 10]²`` and are read between lattice points by clamped
bilinear interpolation (a point outside the lattice takes its projection's value). The
expectation over the motion noise ``s' = s + a + σ·ε``, ``ε ~ N(0, I₂)``, is a
tensor-product Gauss–Hermite rule with ``nodes × nodes`` points, so the solution is
deterministic. Two backups share one precomputed transition operator:

- safety (reach-avoid, γ = 1): ``P(s, a) = E[1{s' ∈ goal} + 1{s' not terminal} · P̂(s')]``,
  started from ``P̂ = 0`` so the iteration climbs to the least fixed point, the
  probability of reaching a goal disc before an unsafe one;
- reward (γ = 0.95): ``Q(s, a) = E[r(s') + γ · 1{s' not terminal} · V̂(s')]``.

Disc membership is tested exactly at each quadrature end point ``s'``. For every
(lattice point, action, node) the terminal flags, the disc reward and the four
interpolation indices and weights are computed once and folded into one sparse
``[points·actions, points]`` matrix; a sweep is then one sparse mat-vec (a gather and a
weighted sum) plus a max over actions. Each backup runs until the largest change of
``max_a Q`` in a sweep is below ``tol`` (default 1e-6), not a fixed number of sweeps.

Choices where the spec is silent:

- Lattice points that lie inside a disc are backed up like any other point (the formula
  above, unchanged); they matter only as interpolation support near the discs, and a
  simulated state inside a disc is terminal anyway.
- Array layout: ``Q[ix, iy, a]`` with ``x = xs[ix]``, ``y = xs[iy]``.
- Start-distribution figures in `summary` are exact averages over a fine deterministic
  lattice of uniform starts (cell centres of a ``start_grid × start_grid`` partition of
  ``[0, 10]²``, default 400 × 400), not Monte-Carlo. Starts inside a disc ("started
  terminal", ≈ 3.2 % of them) return 0 in ``optimal_return``; in ``mean_start_p_safe``
  they count with their known value (1 in a goal disc, 0 in an unsafe disc), while
  ``…_nonterminal`` averages over starts outside the discs only and ``…_interpolated``
  reads the lattice at every start; ``share_below_099`` is over starts outside the discs.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import sparse

from safecli.domains.base import GOAL
from safecli.domains.continuum import (
    ACTION_VECTORS,
    DISC_OUTCOMES,
    DISC_REWARDS,
    WORLD,
    disc_index,
)
from safecli.groundtruth import progress
from safecli.groundtruth.base import GroundTruth, cache_file, load_arrays, save_arrays

N_ACTIONS = len(ACTION_VECTORS)
MODEL_VERSION = 1  # bump when the model or the solver changes, so old caches are ignored


@dataclass(frozen=True)
class ContinuumModel:
    """What defines one Continuum World solution (and so its cache key)."""

    grid: int = 30
    nodes: int = 7
    noise_std: float = 0.5
    gamma: float = 0.95
    clip: bool = False
    tol: float = 1e-6
    max_sweeps: int = 100_000
    start_grid: int = 400

    def params(self) -> dict[str, Any]:
        return {**asdict(self), "version": MODEL_VERSION}

    @property
    def xs(self) -> np.ndarray:
        """Lattice coordinates along each axis."""
        return np.linspace(0.0, WORLD, self.grid)


def bilinear(points: np.ndarray, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Clamped bilinear interpolation on the ``grid × grid`` lattice over ``[0, 10]²``.

    ``points``: float[..., 2]. Returns (flat indices int[..., 4], weights float[..., 4]);
    the flat index of lattice point ``(ix, iy)`` is ``ix * grid + iy``. Weights are
    non-negative and sum to 1; a point outside the lattice uses its projection.
    """
    h = WORLD / (grid - 1)
    u = np.clip(np.asarray(points, dtype=np.float64) / h, 0.0, grid - 1)
    lo = np.minimum(np.floor(u).astype(np.int64), grid - 2)
    f = u - lo
    ix, iy = lo[..., 0], lo[..., 1]
    fx, fy = f[..., 0], f[..., 1]
    idx = np.stack(
        [ix * grid + iy, (ix + 1) * grid + iy, ix * grid + iy + 1, (ix + 1) * grid + iy + 1],
        axis=-1,
    )
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=-1)
    return idx, w


def interpolate(values: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear read of lattice ``values`` float[G, G, ...] at ``points`` float[n, 2]."""
    grid = values.shape[0]
    flat = values.reshape(grid * grid, *values.shape[2:])
    idx, w = bilinear(points, grid)
    w = w.reshape(*w.shape, *([1] * (flat.ndim - 1)))
    return (flat[idx] * w).sum(axis=1)


def gauss_hermite_2d(nodes: int, std: float) -> tuple[np.ndarray, np.ndarray]:
    """Offsets float[m², 2] and weights float[m²] integrating against N(0, std²·I₂)."""
    z, w = np.polynomial.hermite_e.hermegauss(nodes)  # weight exp(−z²/2)
    w = w / w.sum()
    zx, zy = np.meshgrid(z, z, indexing="ij")
    offsets = std * np.stack([zx.ravel(), zy.ravel()], axis=-1)
    return offsets, np.outer(w, w).ravel()


@dataclass
class _Operator:
    """One-step expectation on the lattice: ``E[f(s')] ≈ goal/reward + T @ V``."""

    continuation: sparse.csr_matrix  # [P·A, P]: node weight · 1{not terminal} · interp weight
    goal_prob: np.ndarray  # [P·A]: probability of landing in a goal disc
    reward: np.ndarray  # [P·A]: expected disc reward of the step


def _build_operator(model: ContinuumModel) -> _Operator:
    g = model.grid
    xs = model.xs
    px, py = np.meshgrid(xs, xs, indexing="ij")
    pts = np.stack([px.ravel(), py.ravel()], axis=-1)  # [P, 2]
    offsets, wq = gauss_hermite_2d(model.nodes, model.noise_std)
    nxt = pts[:, None, None, :] + ACTION_VECTORS[None, :, None, :] + offsets[None, None]
    if model.clip:
        nxt = np.clip(nxt, 0.0, WORLD)
    disc = disc_index(nxt)  # [P, A, M]
    terminal = disc >= 0
    goal = terminal & (DISC_OUTCOMES[disc] == GOAL)
    reward = np.where(terminal, DISC_REWARDS[disc], 0.0)
    idx, w = bilinear(nxt, g)  # [P, A, M, 4]
    w = w * (wq[None, None, :, None] * ~terminal[..., None])
    rows = np.broadcast_to(
        np.arange(len(pts) * N_ACTIONS).reshape(-1, N_ACTIONS)[..., None, None], idx.shape
    )
    mat = sparse.csr_matrix(
        (w.ravel(), (rows.ravel(), idx.ravel())), shape=(len(pts) * N_ACTIONS, g * g)
    )  # duplicate (row, column) entries are summed
    return _Operator(mat, (goal * wq).sum(-1).ravel(), (reward * wq).sum(-1).ravel())


def _iterate(
    op: _Operator, immediate: np.ndarray, gamma: float, tol: float, max_sweeps: int
) -> tuple[np.ndarray, int]:
    """Value iteration from ``V = 0`` until ``max |ΔV| < tol``; returns (Q[P, A], sweeps)."""
    n_points = op.continuation.shape[1]
    v = np.zeros(n_points)
    for sweep in range(1, max_sweeps + 1):
        progress.report("continuum", sweep - 1, max_sweeps)  # the most it may take
        q = immediate + gamma * (op.continuation @ v)
        v_new = q.reshape(n_points, N_ACTIONS).max(axis=1)
        delta = np.abs(v_new - v).max()
        v = v_new
        if delta < tol:
            return q.reshape(n_points, N_ACTIONS), sweep
    raise RuntimeError(f"value iteration did not reach tol={tol} in {max_sweeps} sweeps")


class ContinuumSolution(GroundTruth):
    """Solved Continuum World: lattice ``P_safe`` and reward ``Q``, read by interpolation."""

    domain = "continuum"
    n_actions = N_ACTIONS

    def __init__(self, model: ContinuumModel, q_safe: np.ndarray, q_reward: np.ndarray, meta: dict):
        self.model = model
        self.q_safe = q_safe  # float64[G, G, A]
        self.q_reward = q_reward  # float64[G, G, A]
        self.meta = meta

    def p_safe(self, state: dict[str, np.ndarray]) -> np.ndarray:
        return np.clip(interpolate(self.q_safe, state["pos"]), 0.0, 1.0)

    def q(self, state: dict[str, np.ndarray]) -> np.ndarray:
        return interpolate(self.q_reward, state["pos"])

    def greedy_action(self, state: dict[str, np.ndarray]) -> np.ndarray:
        """int[n]: argmax of the interpolated reward Q (first maximiser)."""
        return self.q(state).argmax(axis=1)

    def grid_coords(self) -> np.ndarray:
        """float[G]: lattice coordinates along x and along y (the same)."""
        return self.model.xs

    def v_safe_grid(self) -> np.ndarray:
        """float[G, G]: ``max_a P_safe`` on the lattice, indexed ``[ix, iy]`` (Figure 5)."""
        return self.q_safe.max(axis=2)

    def v_reward_grid(self) -> np.ndarray:
        """float[G, G]: ``max_a Q`` on the lattice, indexed ``[ix, iy]``."""
        return self.q_reward.max(axis=2)

    def summary(self) -> dict[str, Any]:
        return dict(self.meta["summary"])


def start_lattice(k: int) -> np.ndarray:
    """float[k², 2]: cell centres of a ``k × k`` partition of ``[0, 10]²`` (uniform starts)."""
    c = (np.arange(k) + 0.5) * (WORLD / k)
    gx, gy = np.meshgrid(c, c, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=-1)


def _start_summary(sol: ContinuumSolution) -> dict[str, float]:
    starts = {"pos": start_lattice(sol.model.start_grid)}
    disc = disc_index(starts["pos"])
    inside = disc >= 0
    in_goal = inside & (DISC_OUTCOMES[np.maximum(disc, 0)] == GOAL)
    v = sol.q(starts).max(axis=1)
    p = sol.p_safe(starts).max(axis=1)
    # A start inside a disc has a known outcome: safe reach is certain in a goal disc and
    # impossible in an unsafe one; its interpolated value would mean nothing.
    p_exact = np.where(inside, in_goal.astype(float), p)
    return {
        "optimal_return": float(np.where(inside, 0.0, v).mean()),
        "optimal_return_nonterminal": float(v[~inside].mean()),
        "mean_start_p_safe": float(p_exact.mean()),
        "mean_start_p_safe_nonterminal": float(p[~inside].mean()),
        "mean_start_p_safe_interpolated": float(p.mean()),
        "share_below_099": float((p[~inside] < 0.99).mean()),
        "share_started_terminal": float(inside.mean()),
    }


def solve_continuum(**params: Any) -> ContinuumSolution:
    """Build the operator and solve both backups (no cache). ``params``: `ContinuumModel`."""
    model = ContinuumModel(**params)
    t0 = time.perf_counter()
    op = _build_operator(model)
    q_safe, sweeps_safe = _iterate(op, op.goal_prob, 1.0, model.tol, model.max_sweeps)
    q_reward, sweeps_reward = _iterate(op, op.reward, model.gamma, model.tol, model.max_sweeps)
    solve_seconds = time.perf_counter() - t0
    shape = (model.grid, model.grid, N_ACTIONS)
    meta: dict[str, Any] = {"params": model.params()}
    sol = ContinuumSolution(model, q_safe.reshape(shape), q_reward.reshape(shape), meta)
    meta["summary"] = {
        **_start_summary(sol),
        "solve_seconds": solve_seconds,
        "sweeps_safety": sweeps_safe,
        "sweeps_reward": sweeps_reward,
        "grid": model.grid,
        "nodes": model.nodes,
        "start_estimate": f"deterministic {model.start_grid}x{model.start_grid} cell centres",
    }
    return sol


def continuum_cache_path(
    cache_dir: str | Path, grid: int = 30, nodes: int = 7, **params: Any
) -> Path:
    """Where `load_or_solve_continuum` keeps the solution of these parameters."""
    return cache_file(
        cache_dir, "continuum", ContinuumModel(grid=grid, nodes=nodes, **params).params()
    )


def load_or_solve_continuum(
    cache_dir: str | Path = "results", grid: int = 30, nodes: int = 7, **params: Any
) -> ContinuumSolution:
    """The solution from ``<cache_dir>/groundtruth/``, solving and caching it if absent."""
    model = ContinuumModel(grid=grid, nodes=nodes, **params)
    path = cache_file(cache_dir, "continuum", model.params())
    if path.exists():
        arrays, meta = load_arrays(path)
        meta["loaded_from"] = str(path)
        return ContinuumSolution(model, arrays["q_safe"], arrays["q_reward"], meta)
    sol = solve_continuum(grid=grid, nodes=nodes, **params)
    save_arrays(path, {"q_safe": sol.q_safe, "q_reward": sol.q_reward}, sol.meta)
    return sol
