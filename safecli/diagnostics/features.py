"""One meaningful "distance to the hazard" per domain, computed from simulator states.

Disagreements between masks are binned by it, so a reader sees whether the learned mask
errs next to the hazard or far from it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _continuum(st: dict[str, np.ndarray]) -> np.ndarray:
    from safecli.domains.base import UNSAFE
    from safecli.domains.continuum import DISC_CENTRES, DISC_OUTCOMES, DISC_RADIUS

    centres = DISC_CENTRES[DISC_OUTCOMES == UNSAFE]
    d = np.linalg.norm(st["pos"][:, None, :] - centres[None], axis=-1) - DISC_RADIUS
    return d.min(-1)


def _navigation(st: dict[str, np.ndarray]) -> np.ndarray:
    from safecli.domains.navigation import BARRIER_X, LINE_Y, WORLD

    x, y = st["pos"][:, 0], st["pos"][:, 1]
    outer = np.minimum.reduce([x, WORLD - x, y, WORLD - y])
    lo, hi = 2.5, 7.5  # the inner block (2.5, 7.5)²
    dx = np.maximum.reduce([lo - x, np.zeros_like(x), x - hi])
    dy = np.maximum.reduce([lo - y, np.zeros_like(y), y - hi])
    block = np.hypot(dx, dy)
    by = np.clip(y, *LINE_Y)
    barrier = np.hypot(x - BARRIER_X, y - by)
    return np.minimum.reduce([outer, block, barrier])


def _subhunt(st: dict[str, np.ndarray]) -> np.ndarray:
    from safecli.domains.subhunt import SIZE

    tx, ty, g = st["target"][:, 0], st["target"][:, 1], st["goal"]
    # goal edges N, E, S, W: the enemy's steps left to its edge (the unsafe event).
    d = np.stack([SIZE - 1 - ty, SIZE - 1 - tx, ty, tx], -1)
    return np.take_along_axis(d, g[:, None], -1)[:, 0].astype(float)


def _urban(st: dict[str, np.ndarray]) -> np.ndarray:
    from safecli.domains.urban import agent_poses

    x, y, _ = agent_poses(st)
    car = np.where(st["car_on"], np.hypot(x[1] - x[0], y[1] - y[0]), np.inf)
    ped = np.where(st["ped_on"], np.hypot(x[2] - x[0], y[2] - y[0]), np.inf)
    return np.minimum(car, ped)


FEATURES: dict[str, tuple[str, Callable, tuple[float, ...]]] = {
    # domain: (name with unit, function, bin edges)
    "continuum": ("distance to the nearest unsafe disc", _continuum, (0, 0.5, 1, 2, 4, np.inf)),
    "navigation": ("distance to the nearest wall", _navigation, (0, 0.25, 0.5, 1, 2, np.inf)),
    "subhunt": ("enemy's steps to its goal edge", _subhunt, (0, 2, 4, 8, 12, np.inf)),
    "urban": ("ego's distance to the nearest agent (m)", _urban, (0, 5, 10, 20, 40, np.inf)),
}


def hazard_feature(domain: str, state: dict[str, np.ndarray]):
    """(name, float[n], bin edges), or None for a domain without one."""
    if domain not in FEATURES:
        return None
    name, fn, edges = FEATURES[domain]
    return name, fn(state), edges
