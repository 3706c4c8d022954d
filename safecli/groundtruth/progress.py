"""Progress of a value-iteration solve, for whoever shows it (the CLI's progress bar).

Solvers call `report(domain, done, total)` as they go (Urban: per ego position block,
Sub Hunt and Continuum World: per sweep); a caller that wants to see it wraps the solve
in ``with reporting(callback):``. Without one, `report` costs a global read.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

Callback = Callable[[str, int, int], None]  # (domain, done, total)
_callback: Callback | None = None


def report(domain: str, done: int, total: int) -> None:
    if _callback is not None:
        _callback(domain, done, total)


@contextlib.contextmanager
def reporting(callback: Callback) -> Iterator[None]:
    global _callback
    before, _callback = _callback, callback
    try:
        yield
    finally:
        _callback = before
