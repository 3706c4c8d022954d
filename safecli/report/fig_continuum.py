"""Figure 5: Continuum World ``max_a P_safe`` — value iteration against the learned mask.

Both maps live on the same 100 × 100 grid over ``[0, 10]²`` (``xs = linspace(0, 10, 100)``,
array row = y index, column = x index, as the runner stores ``v_safe_grid_100``):

- value iteration: the ground-truth solution of `safecli.groundtruth` (the one VI-DQN
  uses, cached beside the database), read at the grid points by its multilinear
  interpolation;
- learned: the ``v_safe_grid_100`` array of each finished run, averaged over its seeds
  (Two-DQN, and Joint-DQN when present), at the θ chosen by `safecli.report.select`
  (Two-DQN's stage 1 does not depend on θ).

The mean absolute error is taken over grid points outside the four discs (inside them the
state is terminal, so neither map means anything there); the error over all points is
recorded too, in ``fig5.json`` with the seeds behind each map.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from safecli.algorithms import paper_learned_mask_algorithms
from safecli.report.plotting import ALGO_LABEL, FigureResult, new_figure, no_data, save
from safecli.report.select import one_cell_per_algo, theta_label
from safecli.store.queries import runs_frame
from safecli.store.runs import get_array

ARRAY = "v_safe_grid_100"
GRID = 100
LEARNED = paper_learned_mask_algorithms()  # the figure draws their P_safe

CAPTION = (
    "Continuum World: probability of being safe U_safe(s) = max_a P_safe(s, a) on a "
    "100 × 100 grid. Left: value iteration on the discretised model (multilinear "
    "interpolation between lattice points); right of it: the mask learned by DQN-style "
    "training without a model (mean over seeds), on the same colour scale. Bottom: learned "
    "minus value iteration. MAE: mean absolute difference over grid points outside the "
    "four terminal discs (outlined)."
)


def grid_points(n: int = GRID) -> tuple[np.ndarray, np.ndarray]:
    """(xs float[n], points float[n·n, 2]) in the stored layout: row = y, column = x."""
    from safecli.domains.continuum import WORLD

    xs = np.linspace(0.0, WORLD, n)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    return xs, np.stack([gx.ravel(), gy.ravel()], axis=-1)


def value_iteration_grid(cache_dir: Path) -> tuple[np.ndarray, int | None]:
    """(float[100, 100] ground-truth ``max_a P_safe`` at the grid points (row = y), the
    solver's lattice size)."""
    from safecli.groundtruth import load_or_solve

    _, points = grid_points()
    solution = load_or_solve("continuum", cache_dir)
    lattice = getattr(getattr(solution, "model", None), "grid", None)
    return solution.p_safe({"pos": points}).max(axis=1).reshape(GRID, GRID), lattice


def outside_discs() -> np.ndarray:
    """bool[100, 100]: grid points not in any terminal disc."""
    from safecli.domains.continuum import disc_index

    _, points = grid_points()
    return (disc_index(points) < 0).reshape(GRID, GRID)


def learned_grids(engine) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
    """Per learned algorithm, the seed-mean ``v_safe_grid_100`` of its finished runs."""
    runs = runs_frame(engine)
    if runs.empty:
        return {}, {}
    runs = runs[(runs["status"] == "finished") & runs["algo"].isin(LEARNED)]
    cell, preset = one_cell_per_algo(runs, "continuum")
    grids, info = {}, {}
    for algo, g in cell.groupby("algo"):
        per_seed = _per_seed_arrays(engine, g)
        if not per_seed:
            continue
        grids[algo] = np.mean(list(per_seed.values()), axis=0)
        info[algo] = {
            "preset": preset,
            "theta": None if pd.isna(g["theta"].iloc[0]) else float(g["theta"].iloc[0]),
            "seeds": sorted(per_seed),
            "run_ids": [int(i) for i in g["run_id"]],
        }
    return grids, info


def _per_seed_arrays(engine, runs: pd.DataFrame) -> dict[int, np.ndarray]:
    out = {}
    for r in runs.itertuples():
        a = get_array(engine, int(r.run_id), ARRAY)
        if a is not None and a.shape == (GRID, GRID):
            out[int(r.seed)] = np.asarray(a, dtype=np.float64)
    return out


def mae(a: np.ndarray, b: np.ndarray, where: np.ndarray | None = None) -> float:
    """Mean absolute difference of two maps, optionally over the points ``where``."""
    d = np.abs(a - b)
    return float(d[where].mean() if where is not None else d.mean())


def figure5(engine, out: Path, cache_dir: Path) -> FigureResult:
    """Draw Figure 5 and write fig5.png/.pdf and fig5.json (MAE per learned algorithm)."""
    notes: list[str] = []
    vi, lattice = None, None
    try:
        vi, lattice = value_iteration_grid(cache_dir)
    except Exception as e:  # e.g. the ground-truth module is missing in this install
        notes.append(f"no value-iteration solution: {type(e).__name__}: {e}")
    grids, info = learned_grids(engine)
    if not grids:
        notes.append("no finished Two-DQN/Joint-DQN Continuum World run with a learned grid")
    inside_ok = outside_discs()
    algos = [a for a in LEARNED if a in grids] or ["two-dqn"]
    fig, axes = new_figure(2, 1 + len(algos), 4.4 * (1 + len(algos)), 8.4, layout="constrained")
    extent = (0.0, 10.0, 0.0, 10.0)
    image = None
    if vi is None:
        no_data(axes[0, 0], "value iteration not available")
    else:
        title = f"value iteration ({lattice}×{lattice} lattice, interpolated)"
        image = _heat(axes[0, 0], vi, extent, title, "viridis", 0.0, 1.0)
    _draw_domain(axes[1, 0])
    record: dict = {
        "grid": GRID,
        "vi_lattice": lattice,
        "mae_points": "outside the terminal discs",
        "algos": {},
    }
    diff_image = None
    scale = diff_scale([grids[a] - vi for a in algos if a in grids] if vi is not None else [])
    record["diff_colour_scale"] = scale
    for i, algo in enumerate(algos, start=1):
        label = ALGO_LABEL.get(algo, algo)
        if algo not in grids:
            no_data(axes[0, i], f"no learned {label} mask\n(no finished Continuum World run)")
            no_data(axes[1, i], "no difference to show")
            continue
        learned = grids[algo]
        meta = info[algo]
        seeds = len(meta["seeds"])
        title = f"{label} (learned, {theta_label(meta['theta'])}, {seeds} seed{'s' * (seeds != 1)})"
        image = _heat(axes[0, i], learned, extent, title, "viridis", 0.0, 1.0)
        entry = {**meta}
        if vi is not None:
            err, err_all = mae(learned, vi, inside_ok), mae(learned, vi)
            entry.update(mae=err, mae_all_points=err_all)
            diff_image = _heat(
                axes[1, i],
                learned - vi,
                extent,
                f"{label} − value iteration (MAE {err:.3f})",
                "RdBu_r",
                -scale,
                scale,
            )
            axes[0, i].set_title(f"{title}\nMAE vs value iteration: {err:.3f}", fontsize=9)
            notes.append(
                f"{label}: MAE {err:.4f} outside the discs ({err_all:.4f} over all points)"
            )
        else:
            no_data(axes[1, i], "no value iteration to compare with")
        record["algos"][algo] = entry
    if image is not None:
        fig.colorbar(image, ax=list(axes[0, :]), shrink=0.9, label="max_a P_safe")
    if diff_image is not None:
        fig.colorbar(
            diff_image, ax=list(axes[1, :]), shrink=0.9, label=f"learned − VI (±{scale:.2g})"
        )
    files = save(fig, out, "fig5")
    (out / "fig5.json").write_text(json.dumps(record, indent=2))
    run_ids = sorted({i for m in info.values() for i in m["run_ids"]})
    return FigureResult(
        "fig5", [*files, out / "fig5.json"], CAPTION, notes=notes, data=record, run_ids=run_ids
    )


def diff_scale(diffs: list[np.ndarray]) -> float:
    """A symmetric colour limit fitted to the differences: their 99th percentile of |d|
    (a few outliers at the disc edges would wash the rest out), at least 0.01. Fixed at
    ±1 the typical errors of a few hundredths drew as a blank white panel."""
    if not diffs:
        return 1.0
    values = np.abs(np.concatenate([d.ravel() for d in diffs]))
    values = values[np.isfinite(values)]
    return float(max(np.percentile(values, 99), 0.01)) if len(values) else 1.0


def _heat(ax, values: np.ndarray, extent, title: str, cmap: str, vmin: float, vmax: float):
    im = ax.imshow(values, origin="lower", extent=extent, cmap=cmap, vmin=vmin, vmax=vmax)
    _outline_discs(ax)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return im


def _outline_discs(ax) -> None:
    from matplotlib.patches import Circle

    from safecli.domains.continuum import DISC_CENTRES, DISC_RADIUS

    for centre in DISC_CENTRES:
        ax.add_patch(Circle(centre, DISC_RADIUS, fill=False, color="white", lw=1))


def _draw_domain(ax) -> None:
    """The domain itself, to read the maps against (red unsafe, blue goal discs)."""
    from safecli.domains.continuum import continuum_frame

    continuum_frame(np.zeros((0, 2)), ax=ax)
    ax.set_title("the discs (red: unsafe, blue: goal)", fontsize=9)
