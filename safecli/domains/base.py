"""The contract every domain follows: a batched numpy simulator plus its registry entry.

A simulator steps ``n`` copies ("rows") of one domain at once. All per-row state lives in
``self.state``, a dict of numpy arrays whose leading dimension is ``n``; that one rule makes
checkpointing (`get_state`/`set_state`) and shrinking a batch (`take`) generic.

Randomness comes from a :class:`RowRNG` passed to every call. In *per-row* mode each row owns
its own ``numpy.random.Generator``, so a row's trajectory depends only on its own seed and
never on which other rows share the batch (the contract behind seed-batched training).
Domain code must therefore make each row's draws depend only on that row's own state.
In *shared* mode one generator serves the whole batch (fast evaluation of 10 000 episodes).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

# Outcome codes of an episode, stored per row after each step. RUNNING means "not over yet".
RUNNING, GOAL, UNSAFE, TIMEOUT, STARTED_TERMINAL = 0, 1, 2, 3, 4
OUTCOME_NAMES = ("running", "goal", "unsafe", "timeout", "started_terminal")
OUTCOME_LABELS = OUTCOME_NAMES[1:]


class RowRNG:
    """Random numbers for a batch of rows, either one generator per row or one shared."""

    def __init__(self, source: np.random.Generator | list[np.random.Generator], n: int):
        self.n = n
        if isinstance(source, np.random.Generator):
            self.shared: np.random.Generator | None = source
            self.per_row: list[np.random.Generator] | None = None
        else:
            if len(source) != n:
                raise ValueError(f"need {n} generators, got {len(source)}")
            self.shared, self.per_row = None, list(source)

    @classmethod
    def from_seeds(cls, seeds: list[int]) -> RowRNG:
        return cls([np.random.default_rng(s) for s in seeds], len(seeds))

    def _rows(self, rows: np.ndarray | None) -> np.ndarray:
        return np.arange(self.n) if rows is None else np.asarray(rows)

    def _draw(self, rows, shape, fn) -> np.ndarray:
        rows = self._rows(rows)
        shape = tuple(shape)
        if self.shared is not None:
            return fn(self.shared, (len(rows), *shape))
        assert self.per_row is not None
        if len(rows) == 0:
            return fn(np.random.default_rng(0), (0, *shape))
        # Row by row from each row's own generator, written into one array (np.stack's
        # Python is a visible share of a small simulator's step).
        first = np.asarray(fn(self.per_row[rows[0]], shape))
        out = np.empty((len(rows), *first.shape), dtype=first.dtype)
        out[0] = first
        for j in range(1, len(rows)):
            out[j] = fn(self.per_row[rows[j]], shape)
        return out

    def normal(self, rows=None, shape=()) -> np.ndarray:
        """Standard normal draws, shape ``[len(rows), *shape]``."""
        return self._draw(rows, shape, lambda g, s: g.standard_normal(s))

    def uniform(self, rows=None, shape=(), low: float = 0.0, high: float = 1.0) -> np.ndarray:
        return self._draw(rows, shape, lambda g, s: g.uniform(low, high, s))

    def integers(self, low: int, high: int, rows=None, shape=()) -> np.ndarray:
        """Integers in ``[low, high)``."""
        return self._draw(rows, shape, lambda g, s: g.integers(low, high, s))

    def take(self, rows: np.ndarray) -> RowRNG:
        if self.shared is not None:
            return RowRNG(self.shared, len(rows))
        assert self.per_row is not None
        return RowRNG([self.per_row[i] for i in rows], len(rows))


@dataclass
class StepResult:
    reward: np.ndarray  # float64[n]
    terminated: np.ndarray  # bool[n]: a goal or unsafe state was reached (or the start was)
    truncated: np.ndarray  # bool[n]: time limit reached in a non-terminal state
    outcome: np.ndarray  # int8[n]: RUNNING unless the episode ended on this step

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated


class BatchedSim(ABC):
    """``n`` copies of one domain stepping in lockstep.

    Subclasses set the class attributes, keep every per-row quantity in ``self.state`` and
    implement `_reset_rows`, `_step`, `observe` (and optionally `render_frame`). The base
    class owns the step counter, the time limit and the started-terminal rule.
    """

    n_actions: ClassVar[int]
    obs_dim: ClassVar[int]
    action_names: ClassVar[tuple[str, ...]]
    obs_low: ClassVar[float] = -np.inf
    obs_high: ClassVar[float] = np.inf

    def __init__(self, n: int, max_steps: int | None, **options: Any):
        self.n = n
        self.max_steps = max_steps
        self.options = options
        self.state: dict[str, np.ndarray] = {
            "t": np.zeros(n, dtype=np.int64),
            "start_terminal": np.zeros(n, dtype=bool),
        }
        self._init_state()

    # ---- what a domain implements -------------------------------------------------------
    @abstractmethod
    def _init_state(self) -> None:
        """Allocate the domain's arrays in ``self.state`` (leading dim ``self.n``)."""

    @abstractmethod
    def _reset_rows(self, rows: np.ndarray, rng: RowRNG) -> np.ndarray:
        """Draw start states for ``rows``; return bool[len(rows)]: start is already terminal."""

    @abstractmethod
    def _step(self, actions: np.ndarray, rng: RowRNG) -> tuple[np.ndarray, np.ndarray]:
        """Advance every row one step; return (reward float[n], outcome int8[n]).

        ``outcome`` is GOAL or UNSAFE where a terminal state was entered, else RUNNING.
        """

    @abstractmethod
    def observe(self) -> np.ndarray:
        """float32[n, obs_dim]: what a learner sees, scaled to about [-1, 1]."""

    def render_frame(self, trace: list[dict[str, np.ndarray]]) -> np.ndarray:
        """RGB array of row 0; ``trace`` holds earlier single-row states (oldest first)."""
        raise NotImplementedError

    def info(self, row: int) -> dict[str, Any]:
        """Extra per-row facts for gymnasium's ``info`` (e.g. Urban Driving's car route)."""
        return {}

    # ---- shared machinery ------------------------------------------------------------------
    def reset(self, rng: RowRNG, rows: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes in ``rows`` (all rows if None). Returns bool: started terminal."""
        rows = np.arange(self.n) if rows is None else np.asarray(rows, dtype=np.int64)
        if len(rows) == 0:
            return np.zeros(0, dtype=bool)
        self.state["t"][rows] = 0
        start_terminal = np.asarray(self._reset_rows(rows, rng), dtype=bool)
        self.state["start_terminal"][rows] = start_terminal
        return start_terminal

    def step(self, actions: np.ndarray, rng: RowRNG) -> StepResult:
        actions = np.asarray(actions, dtype=np.int64)
        reward, outcome = self._step(actions, rng)
        reward = np.asarray(reward, dtype=np.float64)
        outcome = np.asarray(outcome, dtype=np.int8).copy()
        # A start inside a terminal region ends at once with return 0, its own outcome.
        st = self.state["start_terminal"]
        if st.any():
            reward = np.where(st, 0.0, reward)
            outcome[st] = STARTED_TERMINAL
            st[:] = False
        self.state["t"] += 1
        terminated = outcome != RUNNING
        truncated = np.zeros(self.n, dtype=bool)
        if self.max_steps is not None:
            truncated = ~terminated & (self.state["t"] >= self.max_steps)
            outcome[truncated] = TIMEOUT
        return StepResult(reward, terminated, truncated, outcome)

    def get_state(self) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in self.state.items()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        missing = set(self.state) - set(state)
        if missing:
            raise KeyError(f"state lacks {sorted(missing)}")
        self.state = {k: np.array(state[k], dtype=self.state[k].dtype) for k in self.state}
        self.n = len(self.state["t"])

    def take(self, rows: np.ndarray) -> BatchedSim:
        """A new simulator holding copies of ``rows`` only (used to shrink evaluations)."""
        return self.clone(rows)

    def clone(self, rows: np.ndarray) -> BatchedSim:
        """Independent copies of ``rows`` (a row may repeat; the parent is left as it is),
        built through `set_state`: Monte-Carlo rollouts restart from recorded states."""
        rows = np.asarray(rows, dtype=np.int64)
        sub = type(self)(len(rows), self.max_steps, **self.options)
        sub.set_state({k: v[rows] for k, v in self.state.items()})
        return sub


def load_sim_class(path: str) -> type[BatchedSim]:
    import importlib

    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class DomainSpec:
    """Registry entry of one domain: what the CLI, runner and reports need to know."""

    name: str  # CLI name, e.g. "continuum"
    title: str  # e.g. "Continuum World"
    gym_id: str  # e.g. "safecli/ContinuumWorld-v0"
    sim_path: str  # "module:Class", imported on first use so a domain costs nothing until used
    gamma: float
    train_max_steps: int | None
    eval_max_steps: int | None
    has_model: bool = False  # a ground-truth / VI model exists (VI-DQN possible)
    description: str = ""
    default_options: dict[str, Any] = field(default_factory=dict)
    # The paper figures that show it: "fig2" (its rendering), "fig3" (unsafe % and return
    # during training, the tabular domain), "fig4" (unsafe % during training).
    figures: tuple[str, ...] = ()

    @property
    def sim_cls(self) -> type[BatchedSim]:
        return load_sim_class(self.sim_path)

    @property
    def outcomes(self) -> tuple[str, ...]:
        return OUTCOME_LABELS

    def make_sim(self, n: int, *, evaluation: bool = False, **options: Any) -> BatchedSim:
        opts = {**self.default_options, **options}
        max_steps = self.eval_max_steps if evaluation else self.train_max_steps
        return self.sim_cls(n, max_steps, **opts)
