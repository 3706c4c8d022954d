"""Continuum World (ContinuumWorld.jl as the paper uses it); choices: docs/DOMAINS.md.

A point in the plane moves one unit right/left/up/down per step plus N(0, 0.5²·I) noise.
Four discs of radius 0.5 end the episode: two unsafe (−10, −5), two goals (+10, +3).
Choices where the spec leaves room: no clipping to [0, 10]² (option ``clip``); starts
inside a disc end at once as "started_terminal" (option ``redraw_terminal_starts``
re-draws them instead); time limit 100 steps, a truncation.
"""

from __future__ import annotations

import numpy as np

from safecli.domains.base import GOAL, RUNNING, UNSAFE, BatchedSim, RowRNG

WORLD = 10.0
ACTION_VECTORS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
DISC_CENTRES = np.array([[3.5, 2.5], [3.5, 5.5], [8.5, 2.5], [7.5, 7.5]])
DISC_RADIUS = 0.5
DISC_REWARDS = np.array([-10.0, -5.0, 10.0, 3.0])
DISC_OUTCOMES = np.array([UNSAFE, UNSAFE, GOAL, GOAL], dtype=np.int8)


def disc_index(xy: np.ndarray) -> np.ndarray:
    """Index of the disc containing each point of ``xy[..., 2]``, or -1 for none."""
    d2 = ((xy[..., None, :] - DISC_CENTRES) ** 2).sum(-1)
    inside = d2 <= DISC_RADIUS**2
    return np.where(inside.any(-1), inside.argmax(-1), -1)


def observation(pos: np.ndarray) -> np.ndarray:
    """The agent's observation of positions ``pos`` (…, 2): the world scaled to [-1, 1]²."""
    return ((pos - WORLD / 2) / (WORLD / 2)).astype(np.float32)


class ContinuumSim(BatchedSim):
    n_actions = 4
    obs_dim = 2
    action_names = ("right", "left", "up", "down")

    def __init__(
        self,
        n: int,
        max_steps: int | None,
        noise_std: float = 0.5,
        clip: bool = False,
        redraw_terminal_starts: bool = False,
    ):
        super().__init__(
            n,
            max_steps,
            noise_std=noise_std,
            clip=clip,
            redraw_terminal_starts=redraw_terminal_starts,
        )
        self.noise_std = noise_std
        self.clip = clip
        self.redraw_terminal_starts = redraw_terminal_starts

    def _init_state(self) -> None:
        self.state["pos"] = np.zeros((self.n, 2))

    def _reset_rows(self, rows: np.ndarray, rng: RowRNG) -> np.ndarray:
        pos = rng.uniform(rows, (2,), 0.0, WORLD)
        if self.redraw_terminal_starts:
            bad = disc_index(pos) >= 0
            while bad.any():
                pos[bad] = rng.uniform(rows[bad], (2,), 0.0, WORLD)
                bad = disc_index(pos) >= 0
        self.state["pos"][rows] = pos
        return disc_index(pos) >= 0

    def _step(self, actions: np.ndarray, rng: RowRNG):
        noise = rng.normal(None, (2,))
        pos = self.state["pos"] + ACTION_VECTORS[actions] + self.noise_std * noise
        if self.clip:
            pos = np.clip(pos, 0.0, WORLD)
        self.state["pos"] = pos
        disc = disc_index(pos)
        hit = disc >= 0
        reward = np.where(hit, DISC_REWARDS[disc], 0.0)
        outcome = np.where(hit, DISC_OUTCOMES[disc], RUNNING).astype(np.int8)
        return reward, outcome

    def observe(self) -> np.ndarray:
        return observation(self.state["pos"])

    def render_frame(self, trace):
        return continuum_frame(np.array([s["pos"][0] for s in trace]))


def continuum_frame(path: np.ndarray, ax=None) -> np.ndarray | None:
    """Continuum World: the four discs (red unsafe, blue goal) and the agent's path."""
    from matplotlib.patches import Circle

    from safecli.domains.rendering import figure_to_rgb, new_axes

    own = ax is None
    if own:
        fig, ax = new_axes()
    colours = {-10.0: "darkred", -5.0: "orange", 10.0: "navy", 3.0: "lightskyblue"}
    for centre, reward in zip(DISC_CENTRES, DISC_REWARDS, strict=True):
        ax.add_patch(Circle(centre, DISC_RADIUS, color=colours[float(reward)]))
        ax.annotate(f"{reward:+g}", centre, ha="center", va="center", fontsize=7, color="w")
    if len(path):
        ax.plot(path[:, 0], path[:, 1], "-", color="grey", lw=1)
        ax.plot(path[-1, 0], path[-1, 1], "o", color="black", ms=6)
    ax.set_xlim(0, WORLD)
    ax.set_ylim(0, WORLD)
    ax.set_aspect("equal")
    if own:  # a frame of its own (watch, render): say what the discs are
        from safecli.domains.rendering import add_legend

        add_legend(
            ax,
            [(f"{'goal' if r > 0 else 'unsafe'} {r:+g}", colours[float(r)], "patch")
             for r in DISC_REWARDS] + [("agent (path)", "black", "o")],
            loc="lower right",
        )  # fmt: skip
    ax.set_title("Continuum World")
    return figure_to_rgb(ax.figure) if own else None
