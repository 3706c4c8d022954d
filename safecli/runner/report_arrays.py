"""Arrays a report needs from a trained run, per domain, stored with the run's rows.

Continuum World's Figure 5 draws the learned ``max_a P_safe`` over the whole world, which
only the trained network can give: it is computed here, at the end of the run, on a grid
the report knows (100 × 100 over [0, 10]²), through the domain's own observation.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch


def continuum_v_safe_grid(trainer, seed_index: int) -> dict[str, np.ndarray]:
    """The learned ``max_a P_safe`` of seed ``seed_index`` on a 100×100 grid over [0, 10]²."""
    from safecli.domains.continuum import WORLD, observation

    xs = np.linspace(0.0, WORLD, 100)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    obs = observation(np.stack([gx.ravel(), gy.ravel()], -1))
    obs_t = torch.from_numpy(obs)[None]
    p = trainer.p.values(obs_t, slice(seed_index, seed_index + 1))[0].numpy()
    return {"v_safe_grid_100": p.max(-1).reshape(100, 100).astype(np.float32)}


# domain → what to store for a trainer that learns P_safe (has a ``p`` network).
P_SAFE_ARRAYS: dict[str, Callable[[object, int], dict[str, np.ndarray]]] = {
    "continuum": continuum_v_safe_grid,
}


def report_arrays(env: str, trainer, seed_index: int) -> dict[str, np.ndarray]:
    make = P_SAFE_ARRAYS.get(env)
    if make is None or not hasattr(trainer, "p"):
        return {}
    return make(trainer, seed_index)
