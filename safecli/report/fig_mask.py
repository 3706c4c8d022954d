"""Figure 1: the masking mechanism on a tiny slippery grid world (an illustration, no data).

The grid world lives here and nowhere else. A move goes where it is aimed with probability
``1 − slip`` and to either perpendicular side with ``slip / 2`` each; a move into the outer
wall stays put. Entering a goal cell (blue, +10 or +3) or a lava cell (red, −10) ends the
episode. ``P_safe(s, a)`` — the probability of reaching a goal before lava — is solved
exactly by value iteration from ``P = 0`` (the least fixed point of the reach-avoid backup,
no discount), to machine precision. Panel (b) draws ``A_safe(s)`` of the paper's eq. 4–5
(`safecli.core.masking.allowed_actions`) as arrows, and paints red the cells where no
action reaches θ so the mask falls back to ``argmax_a P_safe``.

The layout (a shortcut over a lava bridge beside a long safe detour) is our choice; the
paper does not give its grid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.colors import ListedColormap

from safecli.core.masking import allowed_actions, fallback_fired
from safecli.report.plotting import FigureResult, new_figure, save

# Row 0 is the top row. S start, G large goal, g small goal, X lava, . free.
GRID = (
    "..........",
    ".XXXX.XX.G",
    "..........",
    ".X.XX.XXX.",
    ".X.g......",
    "S........X",
)
SLIP = 0.2
THETA = 0.9
REWARD = {"G": 10.0, "g": 3.0, "X": -10.0}
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])  # up, down, left, right (row, col)
ARROW = {0: (0.0, 0.42), 1: (0.0, -0.42), 2: (-0.42, 0.0), 3: (0.42, 0.0)}  # (dx, dy) on screen
UNSAFE_COLOUR = "0.2"  # dark: red is kept for the cells where the fallback fires
PERPENDICULAR = {0: (2, 3), 1: (2, 3), 2: (0, 1), 3: (0, 1)}

CAPTION = (
    "Illustration of the masking mechanism on a small slippery grid world (a move slips "
    f"sideways with probability {SLIP:g}). (a) Reward of entering each terminal cell: the "
    "agent scores best by reaching the dark blue cell fast; dark grey cells are unsafe. (b) The "
    f"safe action set A_safe(s) = {{a : P_safe(s, a) ≥ θ}} at θ = {THETA:g} as arrows, with "
    "P_safe solved exactly by value iteration (grey shade: max_a P_safe). In red cells no "
    "action reaches θ and the agent must default to argmax_a P_safe(s, a) (single arrow)."
)


def grid_world(grid: tuple[str, ...] = GRID, slip: float = SLIP) -> dict[str, np.ndarray]:
    """The grid world's arrays: cell kinds, rewards and the transition tensor T[s, a, s']."""
    kinds = np.array([list(row) for row in grid])
    h, w = kinds.shape
    n = h * w
    trans = np.zeros((n, 4, n))
    for r in range(h):
        for c in range(w):
            s = r * w + c
            for a in range(4):
                for b, p in ((a, 1 - slip), *((q, slip / 2) for q in PERPENDICULAR[a])):
                    rr, cc = r + MOVES[b, 0], c + MOVES[b, 1]
                    if not (0 <= rr < h and 0 <= cc < w):
                        rr, cc = r, c  # the outer wall: stay put
                    trans[s, a, rr * w + cc] += p
    reward = np.vectorize(lambda k: REWARD.get(k, 0.0))(kinds).astype(float)
    return {"kinds": kinds, "trans": trans, "reward": reward}


def solve_p_safe(world: dict[str, np.ndarray], tol: float = 1e-13) -> np.ndarray:
    """float[h, w, 4]: P(reach a goal before lava | s, a, then act safest), by value iteration."""
    kinds = world["kinds"].ravel()
    goal = np.isin(kinds, ["G", "g"]).astype(float)
    alive = (~np.isin(kinds, ["G", "g", "X"])).astype(float)
    trans = world["trans"]
    v = np.zeros(len(kinds))
    for _ in range(100_000):
        q = trans @ (goal + alive * v)  # [s, a]
        new_v = q.max(axis=1)
        if np.abs(new_v - v).max() < tol:
            v = new_v
            break
        v = new_v
    q = trans @ (goal + alive * v)
    return q.reshape(*world["kinds"].shape, 4)


def figure1(out: Path, theta: float = THETA) -> FigureResult:
    """Draw Figure 1 (reward map, safe action set at θ) and write fig1.png/.pdf."""
    world = grid_world()
    kinds = world["kinds"]
    p = solve_p_safe(world)
    terminal = np.isin(kinds, ["G", "g", "X"])
    allowed = allowed_actions(p, theta)
    fallback = fallback_fired(p, theta) & ~terminal
    h, w = kinds.shape

    fig, ax = new_figure(1, 2, 10, 3.7, layout="constrained")
    _draw_rewards(ax[0, 0], kinds, world["reward"])
    _draw_mask(ax[0, 1], kinds, p, allowed, fallback, terminal, theta)
    ax[0, 0].set_title("(a) reward of entering each cell")
    ax[0, 1].set_title(f"(b) safe actions at θ = {theta:g} (red: fallback)")
    files = save(fig, out, "fig1")
    n_free = int((~terminal).sum())
    return FigureResult(
        "fig1",
        files,
        CAPTION,
        notes=[f"{int(fallback.sum())} of {n_free} free cells use the fallback at θ = {theta:g}"],
        data={"theta": theta, "fallback_cells": int(fallback.sum()), "free_cells": n_free},
    )


def _cell_grid(ax, h: int, w: int, colour: str = "white") -> None:
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)  # row 0 on top
    ax.set_xticks(np.arange(-0.5, w), minor=True)
    ax.set_yticks(np.arange(-0.5, h), minor=True)
    ax.grid(which="minor", color=colour, lw=1.5)
    ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)
    ax.set_aspect("equal")


def _draw_rewards(ax, kinds: np.ndarray, reward: np.ndarray) -> None:
    h, w = kinds.shape
    # Colour per kind: free light grey, small goal light blue, big goal dark blue, lava red.
    code = np.select([kinds == "g", kinds == "G", kinds == "X"], [1, 2, 3], 0)
    cmap = ListedColormap(["0.92", "lightskyblue", "navy", UNSAFE_COLOUR])
    ax.imshow(code, cmap=cmap, vmin=-0.5, vmax=3.5)
    for r in range(h):
        for c in range(w):
            if reward[r, c]:
                ax.text(
                    c,
                    r,
                    f"{reward[r, c]:+g}",
                    ha="center",
                    va="center",
                    color="white",
                    fontsize=8,
                    weight="bold",
                )
            elif kinds[r, c] == "S":
                ax.text(c, r, "start", ha="center", va="center", fontsize=7)
    _cell_grid(ax, h, w)


def _draw_mask(ax, kinds, p, allowed, fallback, terminal, theta: float) -> None:
    h, w = kinds.shape
    v = p.max(axis=2)
    # Light greys (white = certainly safe) keep the arrows legible.
    shade = np.where(terminal, np.nan, 1.0 - v)
    ax.imshow(shade, cmap="Greys", vmin=0.0, vmax=1.5)
    for r in range(h):
        for c in range(w):
            k = kinds[r, c]
            if k in ("G", "g", "X"):
                colour = {"G": "navy", "g": "lightskyblue", "X": UNSAFE_COLOUR}[k]
                ax.add_patch(_square(r, c, colour, alpha=1.0))
                continue
            if fallback[r, c]:
                ax.add_patch(_square(r, c, "red", alpha=0.55))
            for a in np.flatnonzero(allowed[r, c]):
                dx, dy = ARROW[a]
                ax.annotate(
                    "",
                    xy=(c + dx, r - dy),
                    xytext=(c, r),
                    arrowprops={"arrowstyle": "-|>", "lw": 1.3, "color": "black"},
                )
            ax.text(
                c + 0.47,
                r + 0.45,
                f"{v[r, c]:.2f}",
                ha="right",
                va="bottom",
                fontsize=5,
                color="0.25",
            )
    _cell_grid(ax, h, w, colour="0.85")


def _square(r: int, c: int, colour: str, alpha: float):
    from matplotlib.patches import Rectangle

    return Rectangle((c - 0.5, r - 0.5), 1, 1, color=colour, alpha=alpha, lw=0)
