"""The learned mask against the value-iteration mask, on the states the policy visits.

A (state, action) pair is *false safe* when the learned P_safe passes θ and the VI P_safe
does not, *false unsafe* the other way round. Rates are shares of the pairs VI calls
unsafe (safe): "of the actions VI would forbid, how many does the learned mask allow".
"""

from __future__ import annotations

import numpy as np

from safecli.core.masking import fallback_fired
from safecli.diagnostics.features import hazard_feature
from safecli.diagnostics.trace import Trace

# Decisions before the episode's end: 1 is the last decision.
BEFORE_END_BINS = ((1, 1), (2, 2), (3, 3), (4, 5), (6, 10), (11, 10**9))


def truth_p_safe(truth, trace: Trace, chunk: int = 50_000) -> np.ndarray:
    """float[D, A]: the ground truth's P_safe of every recorded state (in chunks: the
    Urban grid lookup allocates 64 vertices per state)."""
    parts = []
    for lo in range(0, trace.decisions, chunk):
        idx = np.arange(lo, min(lo + chunk, trace.decisions))
        parts.append(np.asarray(truth.p_safe(trace.rows(idx)), dtype=np.float64))
    return np.concatenate(parts)


def _rates(learned: np.ndarray, vi: np.ndarray) -> dict:
    """learned, vi: bool[..., A] "passes θ". Counts and rates of the two disagreements."""
    vi_unsafe, vi_safe = int((~vi).sum()), int(vi.sum())
    fs, fu = int((learned & ~vi).sum()), int((~learned & vi).sum())
    return {
        "pairs": int(learned.size),
        "vi_unsafe_pairs": vi_unsafe,
        "false_safe": fs,
        "false_safe_rate": fs / vi_unsafe if vi_unsafe else float("nan"),
        "vi_safe_pairs": vi_safe,
        "false_unsafe": fu,
        "false_unsafe_rate": fu / vi_safe if vi_safe else float("nan"),
    }


def compare_with_vi(trace: Trace, p_vi: np.ndarray, theta: float, domain: str) -> dict:
    """Every figure of the learned-vs-VI comparison as plain numbers (JSON-ready)."""
    p = trace.p_safe
    if p is None:
        raise ValueError("the policy has no mask to compare")
    learned, vi = p >= theta, p_vi >= theta
    rows = np.arange(trace.decisions)
    taken = trace.action
    out = {
        "theta": theta,
        "decisions": trace.decisions,
        **_rates(learned, vi),
        "fallback_rate": float(trace.fallback.mean()),
        "vi_fallback_rate": float(fallback_fired(p_vi, theta).mean()),
        "allowed_per_state": float(learned.sum(-1).mean()),
        "vi_allowed_per_state": float(vi.sum(-1).mean()),
        "taken_vi_unsafe_rate": float((~vi[rows, taken]).mean()),
        "saturation": saturation(p),
    }
    out["by_before_end"] = []
    k = trace.before_end
    for lo, hi in BEFORE_END_BINS:
        sel = (k >= lo) & (k <= hi)
        if sel.any():
            label = str(lo) if lo == hi else (f"{lo}–{hi}" if hi < 10**9 else f"≥ {lo}")
            out["by_before_end"].append({"bin": label, **_rates(learned[sel], vi[sel])})
    feat = hazard_feature(domain, trace.state)
    if feat is not None:
        name, values, edges = feat
        out["feature"] = name
        out["by_feature"] = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (values >= lo) & (values < hi)
            if sel.any():
                out["by_feature"].append(
                    {"bin": f"[{lo:g}, {hi:g})", **_rates(learned[sel], vi[sel])}
                )
    return out


def saturation(p: np.ndarray) -> dict:
    """Quantiles of the best and the worst action's P_safe over decisions."""
    best, worst = p.max(-1), p.min(-1)
    q = (0.01, 0.05, 0.5)
    return {
        "best_quantiles": {f"{x:g}": float(np.quantile(best, x)) for x in q},
        "worst_median": float(np.median(worst)),
        "share_all_actions_above_0.99": float((worst >= 0.99).mean()),
    }
