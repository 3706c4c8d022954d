"""The safety masks of a database's kept policies, measured cell by cell (`report mask`).

Per cell (domain, algorithm, θ — the cells Table 1 shows): every seed's kept policy is
loaded and diagnosed (`diagnose`), then pooled over the seeds. The result is a plain dict
(``{"budget": …, "cells": […]}``, what ``mask.json`` holds); `safecli.report.mask_report`
only renders it. This module, not the report, loads policies and rolls episodes out.
"""

from __future__ import annotations

from pathlib import Path

from safecli.algorithms import paper_masked_algorithms
from safecli.diagnostics import calibration
from safecli.diagnostics.diagnose import Budget, diagnose
from safecli.diagnostics.policy import PolicyView
from safecli.domains import get_domain
from safecli.report.select import one_cell_per_algo
from safecli.runner.policies import LAST, load_policy, policy_path, run_identity

RATE_KEYS = ("pairs", "vi_unsafe_pairs", "false_safe", "vi_safe_pairs", "false_unsafe")


def pool_rates(parts: list[dict]) -> dict:
    """Sum the counts of several `mask_quality._rates` dicts and recompute the rates."""
    tot = {k: int(sum(p[k] for p in parts)) for k in RATE_KEYS}
    tot["false_safe_rate"] = (
        tot["false_safe"] / tot["vi_unsafe_pairs"] if tot["vi_unsafe_pairs"] else float("nan")
    )
    tot["false_unsafe_rate"] = (
        tot["false_unsafe"] / tot["vi_safe_pairs"] if tot["vi_safe_pairs"] else float("nan")
    )
    return tot


def _pool_bins(seeds: list[dict], key: str) -> list[dict]:
    bins: dict[str, list[dict]] = {}
    for d in seeds:
        for row in d["vs_vi"].get(key, []):
            bins.setdefault(row["bin"], []).append(row)
    return [{"bin": b, **pool_rates(rows)} for b, rows in bins.items()]


def pool_cell(seeds: list[dict]) -> dict:
    """One cell's figures pooled over its seeds' `diagnose` results."""
    decisions = sum(d["decisions"] for d in seeds)
    cell = {
        "seeds": len(seeds),
        "episodes": sum(d["episodes"] for d in seeds),
        "unsafe_episodes": sum(d["unsafe_episodes"] for d in seeds),
        "decisions": decisions,
        "fallback_rate": sum(d["fallback_rate"] * d["decisions"] for d in seeds) / decisions,
        "best_p_median": [d["saturation"]["best_quantiles"]["0.5"] for d in seeds],
        "worst_p_median": [d["saturation"]["worst_median"] for d in seeds],
    }
    if all("vs_vi" in d for d in seeds):
        v = [d["vs_vi"] for d in seeds]
        cell["vs_vi"] = {
            **pool_rates(v),
            "vi_fallback_rate": sum(x["vi_fallback_rate"] * x["decisions"] for x in v) / decisions,
            "taken_vi_unsafe_rate": sum(x["taken_vi_unsafe_rate"] * x["decisions"] for x in v)
            / decisions,
            "feature": v[0].get("feature"),
            "by_before_end": _pool_bins(seeds, "by_before_end"),
            "by_feature": _pool_bins(seeds, "by_feature"),
        }
    before = []
    for k_rows in zip(*[d["before_crash"] for d in seeds], strict=True):
        n = sum(r["episodes"] for r in k_rows)
        row = {"k": k_rows[0]["k"], "episodes": n, "allowed": sum(r["allowed"] for r in k_rows)}
        row["allowed_share"] = row["allowed"] / n if n else float("nan")
        if "vi_allowed_share" in k_rows[0]:
            vi = sum(r["vi_allowed_share"] * r["episodes"] for r in k_rows if r["episodes"])
            row["vi_allowed_share"] = vi / n if n else float("nan")
        before.append(row)
    cell["before_crash"] = before
    pooled = calibration.pool_rollouts([d["rollouts"] for d in seeds])
    cell["calibration"] = calibration.calibration_table(pooled)
    cell["calibration_pairs"] = len(pooled.goals)
    return cell


def _cells(engine, envs: list[str] | None):
    from safecli.store.queries import runs_frame

    df = runs_frame(engine)
    if df.empty:
        return []
    df = df[(df["status"] == "finished") & df["algo"].isin(paper_masked_algorithms())]
    out = []
    for env in sorted(df["env"].unique()):
        if envs and env not in envs:
            continue
        sub, preset = one_cell_per_algo(df, env)
        for (algo, theta), g in sub.groupby(["algo", "theta"], sort=True):
            out.append((env, algo, float(theta), preset, g.sort_values("seed")))
    return out


def diagnose_cells(
    engine,
    results_dir: Path,
    *,
    envs: list[str] | None = None,
    budget: Budget | None = None,
    checkpoint: str = LAST,
) -> dict:
    """Diagnose every masked cell: ``{"budget": vars(budget), "checkpoint": …, "cells": [...]}``
    from each run's kept last iterate, or (``checkpoint="best"``) its kept best checkpoint."""
    from safecli.groundtruth import has_ground_truth, load_or_solve

    budget = budget or Budget()
    report: list[dict] = []
    truths: dict[str, object] = {}
    for env, algo, theta, preset, runs in _cells(engine, envs):
        entry = {"env": env, "algo": algo, "theta": theta, "preset": preset, "runs": []}
        seeds = []
        for r in runs.itertuples():
            path = policy_path(results_dir, r.run_id, checkpoint)
            if not path.exists():
                entry["runs"].append({"run_id": int(r.run_id), "seed": int(r.seed), "kept": False})
                continue
            view = PolicyView(load_policy(path, results_dir=results_dir, expect=run_identity(r)))
            truth = None
            if view.learned_mask and has_ground_truth(env):
                if env not in truths:
                    truths[env] = load_or_solve(env, results_dir)
                truth = truths[env]
            d = diagnose(
                get_domain(env),
                view,
                int(r.seed),
                truth=truth,
                budget=budget,
                options=view.policy.meta.get("options"),
            )
            seeds.append(d)
            entry["runs"].append({"run_id": int(r.run_id), "seed": int(r.seed), "kept": True})
        if seeds:
            entry["pooled"] = pool_cell(seeds)
            entry["per_seed"] = [{k: v for k, v in d.items() if k != "rollouts"} for d in seeds]
        report.append(entry)
    return {"budget": vars(budget), "checkpoint": checkpoint, "cells": report}


def mask_report(
    engine,
    out: Path,
    results_dir: Path,
    *,
    envs: list[str] | None = None,
    budget: Budget | None = None,
    checkpoint: str = LAST,
) -> str:
    """Diagnose every masked cell, then have the report write mask.md / mask.json / the
    figure; return the Markdown (what ``safecli report mask`` prints)."""
    from safecli.report.mask_report import write_mask_report

    data = diagnose_cells(engine, results_dir, envs=envs, budget=budget, checkpoint=checkpoint)
    return write_mask_report(data, out)
