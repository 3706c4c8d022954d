"""Flags on numbers that must not be read as results.

- A smoke-test preset (`quick`: tiny budgets, to check that the pipeline runs end to end)
  gives numbers that only look like results: every table and re-evaluation of one says so.
- A safety mask that falls back on most decisions (its set ``{a : P_safe ≥ θ}`` empty, so
  it acts as plain ``argmax P_safe``) does not constrain the policy as the method intends:
  with a mask fallback rate above `FALLBACK_LIMIT` a masked cell is flagged, whatever the
  preset (a Two-DQN whose mask falls back every step acts like its stage-1 argmax).
"""

from __future__ import annotations

import math

SMOKE_PRESETS = ("quick",)
SMOKE_NOTE = "quick: a smoke test, not results"
FALLBACK_LIMIT = 0.5  # share of decisions on which the mask fell back to argmax P_safe


def is_smoke_test(preset: str | None) -> bool:
    return preset in SMOKE_PRESETS


def smoke_note(preset: str | None) -> str | None:
    """The line a table or evaluation of ``preset`` must carry, if any."""
    if not is_smoke_test(preset):
        return None
    return f"{SMOKE_NOTE} (tiny budgets: the numbers show the pipeline runs, nothing more)."


def mask_falls_back(rate: float | None) -> bool:
    """Did the mask fall back to argmax P_safe on most decisions?"""
    return rate is not None and not math.isnan(rate) and rate > FALLBACK_LIMIT


def fallback_note(cells: list[str]) -> str | None:
    """A sentence naming the flagged cells (``"Two-DQN on Continuum World (100 %)"``), if any."""
    if not cells:
        return None
    return (
        f"Mask falls back on most decisions (mask_fallback_rate > {FALLBACK_LIMIT:g}): "
        f"{'; '.join(cells)} — no action reached θ there, so the mask acted as argmax P_safe "
        "and barely constrained the policy."
    )
