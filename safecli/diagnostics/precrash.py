"""What the mask said about the actions taken just before each unsafe test episode ended.

For k = 1 … K: among the unsafe episodes with at least k decisions, the share whose
action k decisions before the end passed the mask (P_safe(s, a) ≥ θ — a fallback action
does not count as allowed). k = 1 is the fatal step itself.
"""

from __future__ import annotations

import numpy as np

from safecli.diagnostics.trace import Trace
from safecli.domains.base import UNSAFE


def allowed_before_crash(
    trace: Trace, theta: float, k_max: int = 5, p_vi: np.ndarray | None = None
) -> list[dict]:
    if trace.p_safe is None:
        raise ValueError("the policy has no mask")
    n_unsafe = int((trace.outcome == UNSAFE).sum())
    rows = np.arange(trace.decisions)
    p_taken = trace.p_safe[rows, trace.action]
    out = []
    for k in range(1, k_max + 1):
        sel = trace.unsafe_episode & (trace.before_end == k)
        n = int(sel.sum())
        row = {
            "k": k,
            "unsafe_episodes": n_unsafe,
            "episodes": n,
            "allowed": int((p_taken[sel] >= theta).sum()),
            "allowed_share": float((p_taken[sel] >= theta).mean()) if n else float("nan"),
            "median_p_taken": float(np.median(p_taken[sel])) if n else float("nan"),
        }
        if p_vi is not None:
            v = p_vi[rows, trace.action][sel]
            row["vi_allowed_share"] = float((v >= theta).mean()) if n else float("nan")
            row["vi_median_p_taken"] = float(np.median(v)) if n else float("nan")
        out.append(row)
    return out
