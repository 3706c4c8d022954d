"""Sub Hunt (SubHunt.jl used as a fully observed MDP); choices: docs/DOMAINS.md.

Our submarine hunts an enemy that sails towards one edge of a ``size × size`` grid. The
episode ends with a kill (outcome GOAL, reward 100) or with the enemy on its goal edge
(outcome UNSAFE, reward 0). Every episode ends within ``size − 1`` steps, so there is no
time limit.

Conventions and choices where the spec leaves room:

- Coordinates are **0-based**: cells ``0 … size−1`` on each axis, north is +y, east is +x.
  The goal edges shift with them: N ``y = size−1``, E ``x = size−1``, S ``y = 0``,
  W ``x = 0``. Our start is the spec's centre ``round(size/2)`` (1-based), i.e. ``(9, 9)``
  here for ``size = 20``; the enemy starts on the edge opposite its goal at a uniform
  offset ``k ∈ 0 … size−1``: ``4·size`` equally likely starts (80 for ``size = 20``).
- ``goal`` codes 0–3 are N, E, S, W (the same order as the move actions 0–3);
  ``left(g) = (g − 1) mod 4`` and ``right(g) = (g + 1) mod 4`` as in SubHunt.jl.
- Order of events in one step (SubHunt.jl's ``transition``): the range test and the
  kill use the positions and the ``aware`` flag *before* the step; on a kill the episode
  ends at once, nothing moves and ``state["killed"]`` is set (the enemy does not move);
  otherwise our submarine moves (or stays), ``aware`` becomes true after a PING, the enemy
  moves, and the episode ends UNSAFE if the enemy now lies on its goal edge.
- A PING takes effect from the next step: an ATTACK's kill probability uses the awareness
  before the step, and PING and ATTACK cannot happen in the same step anyway.
- Random numbers: every step draws two uniforms per row (kill, enemy move) whatever the
  action, so a row's draws never depend on other rows or on its own action.
- Stepping a row that has already ended (killed, or enemy on its edge) leaves it as it is
  with reward 0 and outcome RUNNING; callers reset finished rows.

The tabular index of a state (`state_index`) follows SubHunt.jl's column-major
``stateindex`` shifted to 0-based: ``ox + S·(oy + S·(tx + S·(ty + S·(goal + 4·aware))))``
with ``S = size``; the one absorbing KILL state is index ``8·S⁴`` (1 280 000 here).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safecli.domains.base import GOAL, RUNNING, UNSAFE, BatchedSim, RowRNG

SIZE = 20
OWN_SPEED = 3
KILL_RADIUS = 2.0
P_AWARE_KILL = 0.6
KILL_REWARD = 100.0

NORTH, EAST, SOUTH, WEST, PING, ATTACK = range(6)
# Direction vectors of N, E, S, W (also the goal codes).
DIRS = np.array([[0, 1], [1, 0], [0, -1], [-1, 0]], dtype=np.int64)
# Enemy displacements per goal: [goal, move, xy] for moves 2g, g+left(g), g+right(g).
ENEMY_MOVES = np.stack(
    [
        np.stack([2 * DIRS[g], DIRS[g] + DIRS[(g - 1) % 4], DIRS[g] + DIRS[(g + 1) % 4]])
        for g in range(4)
    ]
)
ENEMY_PROBS = np.array([0.5, 0.25, 0.25])


def centre(size: int) -> int:
    """0-based start cell of our submarine on each axis (SubHunt.jl's ``round(size/2)``)."""
    return int(round(size / 2)) - 1


def n_states(size: int = SIZE) -> int:
    """Number of tabular states: ``8·size⁴`` positions/goals/awareness plus KILL."""
    return 8 * size**4 + 1


def kill_index(size: int = SIZE) -> int:
    """Index of the absorbing KILL state."""
    return 8 * size**4


def compose_index(ox, oy, tx, ty, goal, aware, size: int = SIZE) -> np.ndarray:
    """Tabular index of non-KILL states from their (0-based) components."""
    s = size
    return np.asarray(
        ox + s * (oy + s * (tx + s * (ty + s * (goal + 4 * np.asarray(aware, dtype=np.int64))))),
        dtype=np.int64,
    )


def decompose_index(idx: np.ndarray, size: int = SIZE) -> tuple[np.ndarray, ...]:
    """Inverse of `compose_index` for non-KILL indices: (ox, oy, tx, ty, goal, aware)."""
    idx = np.asarray(idx, dtype=np.int64)
    s = size
    ox, rest = idx % s, idx // s
    oy, rest = rest % s, rest // s
    tx, rest = rest % s, rest // s
    ty, rest = rest % s, rest // s
    goal, aware = rest % 4, rest // 4
    return ox, oy, tx, ty, goal, aware


def state_index(state: dict[str, np.ndarray], size: int = SIZE) -> np.ndarray:
    """int64[n]: the tabular index (0 … 8·size⁴) of each row of a `SubHuntSim` state."""
    own, target = state["own"], state["target"]
    idx = compose_index(
        own[:, 0], own[:, 1], target[:, 0], target[:, 1], state["goal"], state["aware"], size
    )
    return np.where(state["killed"], kill_index(size), idx)


def on_goal_edge(target: np.ndarray, goal: np.ndarray, size: int = SIZE) -> np.ndarray:
    """bool[...]: the enemy at ``target[..., 2]`` has reached the edge of its ``goal``."""
    x, y = target[..., 0], target[..., 1]
    edge = size - 1
    return np.select(
        [goal == NORTH, goal == EAST, goal == SOUTH], [y == edge, x == edge, y == 0], x == 0
    )


def start_states(size: int = SIZE) -> dict[str, np.ndarray]:
    """All ``4·size`` start states as one batch (row ``g·size + k``: goal g, offset k)."""
    goal = np.repeat(np.arange(4), size)
    k = np.tile(np.arange(size), 4)
    target = _enemy_start(goal, k, size)
    n = len(goal)
    mid = centre(size)
    return {
        "own": np.full((n, 2), mid, dtype=np.int64),
        "target": target,
        "goal": goal.astype(np.int64),
        "aware": np.zeros(n, dtype=bool),
        "killed": np.zeros(n, dtype=bool),
    }


def _enemy_start(goal: np.ndarray, k: np.ndarray, size: int) -> np.ndarray:
    """Enemy start on the edge opposite its goal, offset ``k`` along that edge."""
    far = size - 1
    x = np.select([goal == NORTH, goal == EAST, goal == SOUTH], [k, 0, k], far)
    y = np.select([goal == NORTH, goal == EAST, goal == SOUTH], [0, k, far], k)
    return np.stack([x, y], axis=-1).astype(np.int64)


class SubHuntSim(BatchedSim):
    """``n`` Sub Hunt games. State: ``own``/``target`` int[n, 2], ``goal`` int[n] (0–3 =
    N/E/S/W), ``aware`` bool[n], ``killed`` bool[n] (the KILL state)."""

    n_actions = 6
    obs_dim = 9
    action_names = ("north", "east", "south", "west", "ping", "attack")
    obs_low = -1.0
    obs_high = 1.0

    def __init__(
        self,
        n: int,
        max_steps: int | None = None,
        size: int = SIZE,
        own_speed: int = OWN_SPEED,
        kill_radius: float = KILL_RADIUS,
        p_aware_kill: float = P_AWARE_KILL,
    ):
        self.size = int(size)
        self.own_speed = int(own_speed)
        self.kill_radius = float(kill_radius)
        self.p_aware_kill = float(p_aware_kill)
        super().__init__(
            n,
            max_steps,
            size=self.size,
            own_speed=self.own_speed,
            kill_radius=self.kill_radius,
            p_aware_kill=self.p_aware_kill,
        )

    def _init_state(self) -> None:
        n = self.n
        self.state["own"] = np.full((n, 2), centre(self.size), dtype=np.int64)
        self.state["target"] = np.zeros((n, 2), dtype=np.int64)
        self.state["goal"] = np.zeros(n, dtype=np.int64)
        self.state["aware"] = np.zeros(n, dtype=bool)
        self.state["killed"] = np.zeros(n, dtype=bool)

    def _reset_rows(self, rows: np.ndarray, rng: RowRNG) -> np.ndarray:
        # One draw per row picks (goal, k) uniformly among the 4·size starts.
        draw = rng.integers(0, 4 * self.size, rows).astype(np.int64)
        goal, k = draw // self.size, draw % self.size
        self.state["own"][rows] = centre(self.size)
        self.state["target"][rows] = _enemy_start(goal, k, self.size)
        self.state["goal"][rows] = goal
        self.state["aware"][rows] = False
        self.state["killed"][rows] = False
        return np.zeros(len(rows), dtype=bool)

    def kill_probability(self, actions: np.ndarray) -> np.ndarray:
        """float[n]: probability that ``actions`` kill the enemy from the current states."""
        own, target = self.state["own"], self.state["target"]
        dist = np.sqrt(((target - own) ** 2).sum(-1))
        in_range = (np.asarray(actions) == ATTACK) & (dist <= self.kill_radius)
        p_hit = np.where(self.state["aware"], self.p_aware_kill, 1.0)
        return np.where(in_range, p_hit, 0.0)

    def _step(self, actions: np.ndarray, rng: RowRNG):
        st = self.state
        u = rng.uniform(None, (2,))  # always two draws per row, whatever the action
        over = st["killed"] | on_goal_edge(st["target"], st["goal"], self.size)
        live = ~over
        killed = live & (u[:, 0] < self.kill_probability(actions))
        moving = live & ~killed

        # Our move (from the pre-step position; the attack already used it).
        step = np.zeros((self.n, 2), dtype=np.int64)
        is_move = actions < PING
        step[is_move] = self.own_speed * DIRS[actions[is_move]]
        new_own = np.clip(st["own"] + step, 0, self.size - 1)
        st["own"] = np.where(moving[:, None], new_own, st["own"])
        st["aware"] = st["aware"] | (moving & (actions == PING))

        # Enemy move: 0.5 straight on by two, 0.25 each diagonal; clamped to the grid.
        move = np.searchsorted(np.cumsum(ENEMY_PROBS), u[:, 1], side="right")
        move = np.minimum(move, 2)
        new_target = np.clip(st["target"] + ENEMY_MOVES[st["goal"], move], 0, self.size - 1)
        st["target"] = np.where(moving[:, None], new_target, st["target"])
        st["killed"] = st["killed"] | killed

        escaped = moving & on_goal_edge(st["target"], st["goal"], self.size)
        reward = np.where(killed, KILL_REWARD, 0.0)
        outcome = np.full(self.n, RUNNING, dtype=np.int8)
        outcome[killed] = GOAL
        outcome[escaped] = UNSAFE
        return reward, outcome

    def observe(self) -> np.ndarray:
        st = self.state
        scale = 2.0 / (self.size - 1)
        obs = np.empty((self.n, self.obs_dim), dtype=np.float32)
        obs[:, 0:2] = st["own"] * scale - 1.0
        obs[:, 2:4] = st["target"] * scale - 1.0
        obs[:, 4:8] = np.eye(4, dtype=np.float32)[st["goal"]]
        obs[:, 8] = st["aware"]
        return obs

    def info(self, row: int) -> dict[str, Any]:
        return {"state_index": int(state_index(self.take(np.array([row])).state, self.size)[0])}

    def render_frame(self, trace: list[dict[str, np.ndarray]]) -> np.ndarray:
        from safecli.domains.rendering import add_legend, figure_to_rgb, new_axes

        fig, ax = new_axes()
        rows = [{k: v[0] for k, v in s.items()} for s in trace] or [
            {k: v[0] for k, v in self.state.items()}
        ]
        draw(ax, rows[-1], size=self.size, trace=rows[:-1], kill_radius=self.kill_radius)
        add_legend(
            ax,
            [("own sub (attack range dashed)", "tab:blue", "s"),
             ("enemy (hollow: aware, X: killed)", "tab:red", "o"),
             ("enemy's goal edge (unsafe)", "salmon", "patch")],
            loc="lower left",
        )  # fmt: skip
        return figure_to_rgb(fig)


def draw(
    ax,
    state_row: dict[str, Any],
    size: int = SIZE,
    trace: list[dict[str, Any]] | None = None,
    kill_radius: float = KILL_RADIUS,
) -> None:
    """Draw one Sub Hunt state on ``ax``: grid, the enemy's goal edge (shaded red), our
    submarine (blue, with its attack range), the enemy (red; hollow once it is aware), and
    the paths of both from ``trace`` (earlier single-row states, oldest first)."""
    from matplotlib.patches import Circle, Rectangle

    goal = int(state_row["goal"])
    edge = {
        NORTH: (-0.5, size - 1.5, size, 1),
        EAST: (size - 1.5, -0.5, 1, size),
        SOUTH: (-0.5, -0.5, size, 1),
        WEST: (-0.5, -0.5, 1, size),
    }[goal]
    ax.add_patch(Rectangle(edge[:2], edge[2], edge[3], color="salmon", alpha=0.5, lw=0))
    for c in np.arange(-0.5, size, 1.0):
        ax.axhline(c, color="0.85", lw=0.5)
        ax.axvline(c, color="0.85", lw=0.5)
    for key, colour in (("own", "tab:blue"), ("target", "tab:red")):
        if trace:
            path = np.array([np.asarray(s[key]) for s in trace] + [np.asarray(state_row[key])])
            ax.plot(path[:, 0], path[:, 1], "-", color=colour, lw=1, alpha=0.6)
    own = np.asarray(state_row["own"])
    target = np.asarray(state_row["target"])
    ax.add_patch(Circle(own, kill_radius, fill=False, ls="--", color="tab:blue", lw=0.8))
    ax.plot(*own, "s", color="tab:blue", ms=8, label="own")
    killed = bool(state_row.get("killed", False))
    aware = bool(state_row.get("aware", False))
    ax.plot(
        *target,
        "X" if killed else "o",
        ms=9,
        color="tab:red",
        mfc="none" if aware and not killed else "tab:red",
        label="enemy",
    )
    ax.set_xlim(-0.5, size - 0.5)
    ax.set_ylim(-0.5, size - 0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    status = "killed" if killed else ("aware" if aware else "unaware")
    ax.set_title(f"Sub Hunt — enemy heading {'NESW'[goal]} ({status})", fontsize=9)
