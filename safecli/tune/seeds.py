"""``--seeds 0-4``: the design seeds a study tunes on (ranges and lists, never a count).

Seeds 1000 and above are reserved for confirmation runs, which must be untouched by any
design choice: a study never trains them.
"""

from __future__ import annotations

from safecli.validation import MAX_SEEDS, BadInput

FIRST_CONFIRMATION_SEED = 1000


def design_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"0,2,5"``, ``"0-4,7"`` → sorted seeds; anything else is `BadInput`."""
    text = text.strip()
    if text.isdigit():
        n = int(text)
        raise BadInput(
            f"--seeds {text}: give the design seeds themselves, a range or a list "
            f"(e.g. 0-{max(n - 1, 0)} or 0,1,2), not a count"
        )
    seeds: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise BadInput(
                f"--seeds {text!r}: expected ranges or seeds, e.g. 0-4 or 0,3,7"
            ) from None
        if a < 0 or b < a:
            raise BadInput(f"--seeds {text!r}: {part.strip()!r} is not an ascending range")
        if b >= FIRST_CONFIRMATION_SEED:
            raise BadInput(
                f"--seeds {text}: seeds >= {FIRST_CONFIRMATION_SEED} are reserved for "
                "confirmation runs; tune on design seeds below it"
            )
        seeds.update(range(a, b + 1))
    if len(seeds) > MAX_SEEDS:
        raise BadInput(f"--seeds: at most {MAX_SEEDS} seeds")
    return sorted(seeds)
