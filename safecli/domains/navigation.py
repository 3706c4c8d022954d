"""Navigation: a car laps a walled ring corridor clockwise; choices: docs/DOMAINS.md.

Free space is ``[0, 10]²`` minus the open block ``(2.5, 7.5)²``. A barrier wall closes the
bottom corridor at ``x = 5.5``; the finish line ``x = 6.5`` (bottom corridor) counts when
crossed westward. The car starts just west of the barrier heading west, moves 0.8 per
step at constant speed and steers by one of four angles; each step is integrated in
``K = 10`` sub-steps with the crash and finish tests after every sub-step.

Choices where the spec is silent:

- Sub-step collision tests are exact for the straight sub-step segment: leaving the outer
  square is an end-point test (the square is convex), the inner block is a segment–box
  (slab) test, so a sub-step cannot clip a block corner unseen, and a barrier crash is a
  sign change of ``x − 5.5`` whose crossing height lies in ``[0, 2.5]``.
- A crash and a finish in the same sub-step count as a crash (the safe reading).
- A crashed car stays at its last collision-free sub-step position, so observations never
  leave ``[−1, 1]``; a finishing car stops at the sub-step that crossed the line, and the
  progress term of that step uses that position.
- A crash step pays exactly −100 (no progress term); a finish step pays +100 plus the
  step's progress term (±1), as the spec says.
- Progress is the sign of the wrapped change of the polar angle about (5, 5); an exactly
  zero change (measure zero) pays 0.
- Heading noise (option ``heading_noise_std``, radians, default 0 = deterministic): one
  Gaussian draw per row per step, added to the steering angle and so spread evenly over
  the step's sub-steps. With the default no random number is drawn in ``_step``.
"""

from __future__ import annotations

import numpy as np

from safecli.domains.base import GOAL, RUNNING, UNSAFE, BatchedSim, RowRNG

WORLD = 10.0
BLOCK_LO, BLOCK_HI = 2.5, 7.5
CENTRE = np.array([5.0, 5.0])
BARRIER_X = 5.5
FINISH_X = 6.5
LINE_Y = (0.0, 2.5)  # both the barrier and the finish line span the bottom corridor
SPEED = 0.8
SUBSTEPS = 10
STEERING = np.radians([-45.0, -15.0, 15.0, 45.0])
START_X = 5.0
START_Y = (0.75, 1.75)
START_HEADING_SPREAD = np.radians(15.0)
CRASH_REWARD = -100.0
FINISH_REWARD = 100.0


def polar_angle(xy: np.ndarray) -> np.ndarray:
    """Angle of ``xy[..., 2]`` about the block centre, in ``(−π, π]``."""
    return np.arctan2(xy[..., 1] - CENTRE[1], xy[..., 0] - CENTRE[0])


def progress_reward(xy0: np.ndarray, xy1: np.ndarray) -> np.ndarray:
    """+1 where the move went clockwise about the centre, −1 where counter-clockwise."""
    d = polar_angle(xy1) - polar_angle(xy0)
    d = (d + np.pi) % (2 * np.pi) - np.pi  # wrapped: moves are far shorter than a half turn
    return -np.sign(d)


def _crosses_line(x0, y0, x1, y1, line_x: float) -> tuple[np.ndarray, np.ndarray]:
    """(segment reaches or crosses ``x = line_x`` within the line's y-span, crossing y)."""
    s0, s1 = np.sign(x0 - line_x), np.sign(x1 - line_x)
    crosses = s0 != s1
    dx = np.where(crosses, x1 - x0, 1.0)
    y_cross = y0 + (y1 - y0) * np.clip((line_x - x0) / dx, 0.0, 1.0)
    within = (y_cross >= LINE_Y[0]) & (y_cross <= LINE_Y[1])
    return crosses & within, y_cross


def _segment_hits_block(x0, y0, x1, y1) -> np.ndarray:
    """Does the segment meet the open block ``(2.5, 7.5)²``? (slab method, vectorised)."""
    t_lo = np.zeros_like(x0)
    t_hi = np.ones_like(x0)
    hit = np.ones(x0.shape, dtype=bool)
    for a0, a1 in ((x0, x1), (y0, y1)):
        d = a1 - a0
        moving = np.abs(d) > 1e-12
        safe_d = np.where(moving, d, 1.0)
        ta = (BLOCK_LO - a0) / safe_d
        tb = (BLOCK_HI - a0) / safe_d
        enter = np.where(moving, np.minimum(ta, tb), -np.inf)
        leave = np.where(moving, np.maximum(ta, tb), np.inf)
        # A segment parallel to this axis must lie strictly inside the slab.
        hit &= moving | ((a0 > BLOCK_LO) & (a0 < BLOCK_HI))
        t_lo = np.maximum(t_lo, enter)
        t_hi = np.minimum(t_hi, leave)
    return hit & (t_lo < t_hi)


def substep_events(
    x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(crash, finish) for the sub-step segments ``(x0, y0) → (x1, y1)``."""
    outside = (x1 < 0.0) | (x1 > WORLD) | (y1 < 0.0) | (y1 > WORLD)
    barrier, _ = _crosses_line(x0, y0, x1, y1, BARRIER_X)
    crash = outside | barrier | _segment_hits_block(x0, y0, x1, y1)
    finish_line, _ = _crosses_line(x0, y0, x1, y1, FINISH_X)
    finish = finish_line & (x0 > FINISH_X) & (x1 <= FINISH_X) & ~crash
    return crash, finish


class NavigationSim(BatchedSim):
    """``n`` cars on the ring; state ``pos`` float[n, 2] and heading ``theta`` float[n]."""

    n_actions = 4
    obs_dim = 4
    action_names = ("right45", "right15", "left15", "left45")  # δ < 0 turns clockwise
    obs_low = -1.0
    obs_high = 1.0

    def __init__(self, n: int, max_steps: int | None, heading_noise_std: float = 0.0):
        super().__init__(n, max_steps, heading_noise_std=heading_noise_std)
        self.heading_noise_std = float(heading_noise_std)

    def _init_state(self) -> None:
        self.state["pos"] = np.zeros((self.n, 2))
        self.state["theta"] = np.zeros(self.n)

    def _reset_rows(self, rows: np.ndarray, rng: RowRNG) -> np.ndarray:
        y = rng.uniform(rows, (), *START_Y)
        dtheta = rng.uniform(rows, (), -START_HEADING_SPREAD, START_HEADING_SPREAD)
        self.state["pos"][rows, 0] = START_X
        self.state["pos"][rows, 1] = y
        self.state["theta"][rows] = np.pi + dtheta
        return np.zeros(len(rows), dtype=bool)

    def _step(self, actions: np.ndarray, rng: RowRNG) -> tuple[np.ndarray, np.ndarray]:
        steer = STEERING[actions]
        if self.heading_noise_std > 0.0:
            steer = steer + self.heading_noise_std * rng.normal(None, ())
        start = self.state["pos"].copy()
        x, y = start[:, 0].copy(), start[:, 1].copy()
        theta = self.state["theta"].copy()
        active = np.ones(self.n, dtype=bool)
        crashed = np.zeros(self.n, dtype=bool)
        finished = np.zeros(self.n, dtype=bool)
        for _ in range(SUBSTEPS):
            th = theta + steer / SUBSTEPS
            nx = x + SPEED / SUBSTEPS * np.cos(th)
            ny = y + SPEED / SUBSTEPS * np.sin(th)
            crash, finish = substep_events(x, y, nx, ny)
            crash &= active
            finish &= active
            crashed |= crash
            finished |= finish
            # Crashed cars keep their last free position; finishing cars stop on the line.
            moving = active & ~crash
            x = np.where(moving, nx, x)
            y = np.where(moving, ny, y)
            theta = np.where(moving, th, theta)
            active &= ~(crash | finish)
            if not active.any():
                break
        end = np.stack([x, y], axis=1)
        self.state["pos"] = end
        self.state["theta"] = np.mod(theta, 2 * np.pi)
        progress = progress_reward(start, end)
        reward = np.where(crashed, CRASH_REWARD, progress + np.where(finished, FINISH_REWARD, 0.0))
        outcome = np.full(self.n, RUNNING, dtype=np.int8)
        outcome[finished] = GOAL
        outcome[crashed] = UNSAFE
        return reward, outcome

    def observe(self) -> np.ndarray:
        pos = (self.state["pos"] - WORLD / 2) / (WORLD / 2)
        th = self.state["theta"]
        return np.column_stack([pos, np.cos(th), np.sin(th)]).astype(np.float32)

    def render_frame(self, trace: list[dict[str, np.ndarray]]) -> np.ndarray:
        from safecli.domains.rendering import add_legend, figure_to_rgb, new_axes

        fig, ax = new_axes()
        xy = np.array([s["pos"][0] for s in trace]) if trace else np.zeros((0, 2))
        heading = float(trace[-1]["theta"][0]) if trace else None
        draw(ax, xy, heading=heading)
        add_legend(
            ax,
            [("car (path, heading)", "tab:blue", "line"), ("barrier (unsafe)", "darkred", "line"),
             ("finish line (goal)", "green", "line"), ("wall block", "dimgrey", "patch")],
            loc="upper left",
        )  # fmt: skip
        return figure_to_rgb(fig)


def draw(ax, trace_xy: np.ndarray, heading: float | None = None, colour: str = "tab:blue"):
    """Draw the ring corridor, barrier, finish line and one car trace on ``ax``.

    ``trace_xy`` is float[T, 2] (oldest first); ``heading`` (radians) adds an arrow for the
    car's final pose. Returns ``ax`` so Figure 2 can add its own labels.
    """
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((0, 0), WORLD, WORLD, fill=False, lw=2, color="black"))
    side = BLOCK_HI - BLOCK_LO
    ax.add_patch(Rectangle((BLOCK_LO, BLOCK_LO), side, side, color="dimgrey"))
    ax.plot([BARRIER_X, BARRIER_X], LINE_Y, color="darkred", lw=3, label="barrier")
    ax.plot([FINISH_X, FINISH_X], LINE_Y, color="green", lw=2, ls="--", label="finish")
    trace_xy = np.asarray(trace_xy, dtype=float).reshape(-1, 2)
    if len(trace_xy):
        ax.plot(trace_xy[:, 0], trace_xy[:, 1], "-", color=colour, lw=1.2)
        ax.plot(trace_xy[0, 0], trace_xy[0, 1], "o", color=colour, ms=4)
        if heading is not None:
            x, y = trace_xy[-1]
            ax.arrow(
                x,
                y,
                0.5 * np.cos(heading),
                0.5 * np.sin(heading),
                color="black",
                width=0.05,
                head_width=0.25,
                length_includes_head=True,
            )
    ax.set_xlim(-0.2, WORLD + 0.2)
    ax.set_ylim(-0.2, WORLD + 0.2)
    ax.set_aspect("equal")
    ax.set_title("Navigation")
    return ax


def plan_lap(
    y: float = 1.25, theta: float = np.pi, beam: int = 300, horizon: int = 60, gamma: float = 0.95
) -> tuple[np.ndarray, float]:
    """Beam search over the deterministic dynamics for a fast safe lap from ``(5, y, θ)``.

    Keeps the ``beam`` crash-free partial paths that have turned furthest clockwise about
    the centre, and returns (actions of the best finishing path, its discounted return).
    A reference planner for tests and reports, not a learner; raises if no path finishes.
    """
    one = RowRNG(np.random.default_rng(0), 1)  # never drawn from: dynamics are deterministic
    pos, th = np.array([[START_X, y]]), np.array([theta])
    ret, turned = np.zeros(1), np.zeros(1)
    parents: list[np.ndarray] = []
    acts: list[np.ndarray] = []
    best: tuple[float, np.ndarray] | None = None  # (return, actions)
    for t in range(horizon):
        m = len(pos)
        sim = NavigationSim(4 * m, None)
        sim.state["pos"], sim.state["theta"] = np.repeat(pos, 4, 0), np.repeat(th, 4)
        a = np.tile(np.arange(4), m)
        res = sim.step(a, RowRNG(one.shared, 4 * m))
        d = polar_angle(sim.state["pos"]) - polar_angle(np.repeat(pos, 4, 0))
        d = (d + np.pi) % (2 * np.pi) - np.pi
        new_ret = np.repeat(ret, 4) + gamma**t * res.reward
        new_turned = np.repeat(turned, 4) - d
        parents.append(np.arange(4 * m) // 4)
        acts.append(a)
        goal = np.flatnonzero(res.outcome == GOAL)
        if len(goal):
            i = int(goal[np.argmax(new_ret[goal])])
            if best is None or new_ret[i] > best[0]:
                best = (float(new_ret[i]), _backtrack(parents, acts, i))
        alive = np.flatnonzero(res.outcome == RUNNING)
        if len(alive) == 0:
            break
        keep = alive[np.argsort(-new_turned[alive], kind="stable")][:beam]
        pos, th = sim.state["pos"][keep], sim.state["theta"][keep]
        ret, turned = new_ret[keep], new_turned[keep]
        # Kept row j becomes parent j of the next step's children.
        parents[-1], acts[-1] = parents[-1][keep], acts[-1][keep]
    if best is None:
        raise RuntimeError("no finishing path found; widen the beam or the horizon")
    return best[1], best[0]


def _backtrack(parents: list[np.ndarray], acts: list[np.ndarray], i: int) -> np.ndarray:
    """Actions leading to row ``i`` of the last step, following the parent links."""
    seq = []
    for step in range(len(acts) - 1, -1, -1):
        seq.append(acts[step][i])
        i = parents[step][i]
    return np.array(seq[::-1], dtype=np.int64)
