"""How the reports write a number: one rule for significant digits, signs, intervals and
the mark of a missing value, so every table says the same value the same way."""

from __future__ import annotations

import math

MISSING = "—"


def number(value, digits: int = 3, *, signed: bool = False, fixed: bool = False) -> str:
    """``digits`` significant digits (``fixed``: decimals); `MISSING` for None, NaN, ±inf."""
    if value is None or not math.isfinite(value):
        return MISSING
    return format(value, f"{'+' if signed else ''}.{digits}{'f' if fixed else 'g'}")


def with_interval(value, ci, digits: int = 3, *, signed: bool = False, fixed: bool = False) -> str:
    """``value [lo, hi]``, each written by `number`; the value alone without an interval."""
    text = number(value, digits, signed=signed, fixed=fixed)
    if ci is None or text == MISSING:
        return text
    lo, hi = (number(c, digits, signed=signed, fixed=fixed) for c in ci)
    return f"{text} [{lo}, {hi}]"
