"""All mask diagnostics of one trained seed, as one JSON-ready dict.

Budgets are arguments with small defaults (`Budget`): the paper preset's cells take
minutes, the tests' tiny runs seconds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from safecli.core.seeding import DiagnosticStream, stream_seed
from safecli.diagnostics import calibration, mask_quality, precrash, trace
from safecli.diagnostics.policy import PolicyView
from safecli.domains.base import GOAL, TIMEOUT, UNSAFE, DomainSpec


@dataclass(frozen=True)
class Budget:
    episodes: int = 1000  # recorded test episodes per seed
    pairs: int = 200  # (state, action) pairs for the calibration curve
    rollouts: int = 20  # Monte-Carlo copies per pair
    k_max: int = 5  # decisions before the crash to look back


def diagnose(
    domain: DomainSpec,
    policy: PolicyView,
    seed: int,
    *,
    truth=None,
    budget: Budget = Budget(),
    options: dict | None = None,
) -> dict:
    """Record test episodes (seeded ``[seed, 3]``: not the run's own final evaluation),
    then compare with VI (where ``truth`` is given and the mask is learned), look back
    before crashes and roll sampled pairs out (where the policy has a P_safe)."""
    tr = trace.record(
        domain, policy, budget.episodes, stream_seed(seed, DiagnosticStream.TRACE), options=options
    )
    out: dict = {
        "budget": asdict(budget),
        "episodes": budget.episodes,
        "decisions": tr.decisions,
        "unsafe_episodes": int((tr.outcome == UNSAFE).sum()),
        "goal_episodes": int((tr.outcome == GOAL).sum()),
        "timeout_episodes": int((tr.outcome == TIMEOUT).sum()),
    }
    if tr.p_safe is None:
        return out  # an unmasked policy has no mask to diagnose
    theta = float(policy.theta)
    out["fallback_rate"] = float(tr.fallback.mean())
    out["saturation"] = mask_quality.saturation(tr.p_safe)
    p_vi = None
    if truth is not None and policy.learned_mask:
        p_vi = mask_quality.truth_p_safe(truth, tr)
        out["vs_vi"] = mask_quality.compare_with_vi(tr, p_vi, theta, domain.name)
    out["before_crash"] = precrash.allowed_before_crash(tr, theta, budget.k_max, p_vi)
    rng = np.random.default_rng(stream_seed(seed, DiagnosticStream.PAIRS))
    dec, act = calibration.sample_pairs(tr, budget.pairs, rng, domain.sim_cls.n_actions)
    ro = calibration.rollout(
        domain,
        policy,
        tr,
        dec,
        act,
        budget.rollouts,
        stream_seed(seed, DiagnosticStream.ROLLOUTS),
        options=options,
    )
    out["calibration"] = calibration.calibration_table(ro)
    out["rollouts"] = calibration.rollouts_json(ro)
    return out
