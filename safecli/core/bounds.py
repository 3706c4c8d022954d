"""What a setting may hold, declared once per field and read by every check.

A settings dataclass declares each field with `setting(default, ...)`: its range, its
choices, the bounds of a list's items and length, and whether it was added after runs were
stored (`later`: it enters a run's hash only when set away from its default). From that one
declaration come the checks of experiments.toml, ``--set``, ``sweep --param`` and the
Python API (`Bound.problem`), the file's JSON schema (`Bound.pydantic`) and the
hyperparameter docs (`Bound.text`). Every float must be finite; every integer has an upper
bound, so a typo fails here instead of as an overflow or an out-of-memory mid-job.

This module imports nothing of the package: the settings, the schema and the checks stand
on it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

MAX_STEPS = 10**9  # environment steps of one stage: years of CPU beyond this
MAX_EPISODES = 10**6  # evaluation episodes of one phase
MAX_SEEDS = 1000  # seeds train stacked in one job: far beyond this is a typo, not a study
MAX_THETAS = 100


@dataclass(frozen=True)
class Bound:
    """The values a setting may hold (``None``: no such limit)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[str, ...] | None = None
    items: Bound | None = None  # a list's items
    min_items: int = 0
    max_items: int | None = None
    theta: bool = False  # a mask threshold θ: its messages say so
    later: bool = False  # added after runs were stored: hashed only away from its default

    def text(self) -> str:
        """The bound in words: ``in [0, 1]``, ``>= 1 and <= 1000``, ``one of a, b``."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) if c == "" else c for c in self.choices)
        low = self.ge if self.ge is not None else self.gt
        high = self.le if self.le is not None else self.lt
        if low is not None and high is not None:
            left = "[" if self.ge is not None else "("
            right = "]" if self.le is not None else ")"
            return f"in {left}{_num(low)}, {_num(high)}{right}"
        parts = [
            f"{op} {_num(v)}"
            for op, v in ((">=", self.ge), (">", self.gt), ("<=", self.le), ("<", self.lt))
            if v is not None
        ]
        return " and ".join(parts) or "any value"

    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value`` (``must be …, got …``), or None when it fits."""
        if value is None:
            return None  # an optional setting left to its default rule
        if isinstance(value, list | tuple):
            return self._list_problem(value)
        if isinstance(value, bool) or self.choices is not None:
            if self.choices is not None and value not in self.choices:
                return f"must be {self.text()}, got {value!r}"
            return None
        if not isinstance(value, int | float):
            return None
        subject = "θ " if self.theta else ""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{subject}must be a finite number, got {value}"
        if not self.fits(value):
            return f"{subject}must be {self.text()}, got {value}"
        return None

    def message(self, where: str, value: Any) -> str | None:
        """``where must be …, got …`` (``where: θ must be …`` for a θ), or None if it fits."""
        found = self.problem(value)
        if found is None:
            return None
        return f"{where}: {found}" if found.startswith("θ") else f"{where} {found}"

    def fits(self, value: float) -> bool:
        return not (
            (self.ge is not None and value < self.ge)
            or (self.gt is not None and value <= self.gt)
            or (self.le is not None and value > self.le)
            or (self.lt is not None and value >= self.lt)
        )

    def _list_problem(self, value: list | tuple) -> str | None:
        if len(value) < self.min_items:
            return (
                "must be a non-empty list"
                if self.min_items == 1
                else (f"must hold at least {self.min_items} values, got {len(value)}")
            )
        if self.max_items is not None and len(value) > self.max_items:
            return f"must hold at most {self.max_items} values, got {len(value)}"
        for item in value:
            found = self.items.problem(item) if self.items else None
            if found:
                return found
        return None

    def pydantic(self) -> dict[str, Any]:
        """pydantic ``Field`` arguments of a scalar setting (ranges; choices are Literals)."""
        keys = ("ge", "gt", "le", "lt")
        return {k: getattr(self, k) for k in keys if getattr(self, k) is not None}


def _num(v: float) -> str:
    if isinstance(v, int) and abs(v) >= 10**6 and str(v).rstrip("0") == "1":
        return f"10^{len(str(v)) - 1}"
    return f"{v:g}" if isinstance(v, float) else str(v)


THETA = Bound(ge=0.0, le=1.0, theta=True)
UNIT = Bound(ge=0.0, le=1.0)


def setting(default: Any = dataclasses.MISSING, *, factory: Any = None, **bound: Any):
    """A dataclass field with its `Bound` (``bound=`` a ready one, or its parts)."""
    b = bound.pop("bound", None) or Bound(**bound)
    meta = {"bound": b}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def bound_of(field: dataclasses.Field) -> Bound:
    return field.metadata.get("bound", Bound())


def bounds(cls: type) -> dict[str, Bound]:
    """Each field of settings dataclass ``cls`` with its declared bound."""
    return {f.name: bound_of(f) for f in dataclasses.fields(cls)}


def later_fields(cls: type) -> tuple[str, ...]:
    """The fields of ``cls`` added after runs were stored (hashed only away from default)."""
    return tuple(name for name, b in bounds(cls).items() if b.later)


def normal_theta(theta: float) -> float:
    """θ as a float with -0.0 made 0.0: one value, one cell, one hash."""
    return float(theta) + 0.0
