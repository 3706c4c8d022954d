"""``safecli report mask``: how good each learned (or VI) safety mask is, from kept policies.

Per cell (domain, algorithm, θ — the cells Table 1 shows) and pooled over its seeds:

- against the value-iteration mask, where the domain has a model and the mask is learned:
  false-safe and false-unsafe rates on the states the policy visits at test time, the
  fallback rate of both masks, and where the disagreements sit (by decisions before the
  episode's end and by the domain's distance to the hazard);
- for every masked cell: the calibration of P_safe against Monte-Carlo rollouts
  (`safecli.diagnostics.calibration`, Wilson intervals; a figure and a table), and the share
  of unsafe test episodes whose action k = 1 … 5 decisions before the end passed the mask.

Needs each run's kept policy (``<results>/policies/run-ID.pt``); runs without one are
listed as such. Writes ``mask.md``, ``mask.json`` and ``mask_calibration.png``/``.pdf``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from safecli.diagnostics import calibration
from safecli.diagnostics.diagnose import Budget, diagnose
from safecli.diagnostics.policy import PolicyView
from safecli.domains import get_domain
from safecli.report.select import one_cell_per_algo, theta_label
from safecli.runner.policies import load_policy, policy_path

MASKED = ("two-dqn", "joint-dqn", "vi-dqn")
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
    df = df[(df["status"] == "finished") & df["algo"].isin(MASKED)]
    out = []
    for env in sorted(df["env"].unique()):
        if envs and env not in envs:
            continue
        sub, preset = one_cell_per_algo(df, env)
        for (algo, theta), g in sub.groupby(["algo", "theta"], sort=True):
            out.append((env, algo, float(theta), preset, g.sort_values("seed")))
    return out


def mask_report(
    engine,
    out: Path,
    results_dir: Path,
    *,
    envs: list[str] | None = None,
    budget: Budget | None = None,
) -> str:
    """Diagnose every masked cell; write mask.md / mask.json / the figure; return the md."""
    from safecli.groundtruth import has_ground_truth, load_or_solve

    budget = budget or Budget()
    out.mkdir(parents=True, exist_ok=True)
    report: list[dict] = []
    truths: dict[str, object] = {}
    for env, algo, theta, preset, runs in _cells(engine, envs):
        entry = {"env": env, "algo": algo, "theta": theta, "preset": preset, "runs": []}
        seeds = []
        for r in runs.itertuples():
            path = policy_path(results_dir, r.run_id)
            if not path.exists():
                entry["runs"].append({"run_id": int(r.run_id), "seed": int(r.seed), "kept": False})
                continue
            view = PolicyView(load_policy(path, results_dir=results_dir))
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
    (out / "mask.json").write_text(json.dumps({"budget": vars(budget), "cells": report}, indent=1))
    from safecli.report.fig_calibration import calibration_figure

    fig = calibration_figure(report, out)
    md = to_markdown(report, budget)
    (out / "mask.md").write_text(md)
    return md + f"\nmask: wrote {out / 'mask.md'}, {out / 'mask.json'}, " + ", ".join(map(str, fig))


def _pct(x) -> str:
    return "—" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{100 * x:.1f} %"


def to_markdown(report: list[dict], budget: Budget) -> str:
    lines = [
        "# Safety-mask diagnostics",
        "",
        f"Budget per seed: {budget.episodes} recorded test episodes, {budget.pairs} sampled "
        f"(state, action) pairs × {budget.rollouts} Monte-Carlo rollouts (safest policy "
        "afterwards), k ≤ "
        f"{budget.k_max}. Rates are pooled over the seeds of a cell.",
    ]
    if not report:
        lines += ["", "No finished masked runs in this database."]
    for e in report:
        title = f"{e['env']} / {e['algo']} {theta_label(e['theta'])} ({e['preset']})"
        lines += ["", f"## {title}", ""]
        missing = [r["seed"] for r in e["runs"] if not r["kept"]]
        if missing:
            lines.append(f"Seeds without a kept policy (not diagnosed): {missing}.")
        if "pooled" not in e:
            continue
        c = e["pooled"]
        lines += [
            f"{c['seeds']} seed(s), {c['episodes']} episodes, {c['decisions']} decisions, "
            f"{c['unsafe_episodes']} unsafe. Fallback rate {_pct(c['fallback_rate'])}. "
            "Median over decisions of the best / worst action's P_safe, per seed: "
            + ", ".join(
                f"{b:.5f} / {w:.5f}"
                for b, w in zip(c["best_p_median"], c["worst_p_median"], strict=True)
            )
            + ".",
        ]
        if "vs_vi" in c:
            lines += _vs_vi_lines(c)
        lines += _before_crash_lines(c["before_crash"])
        lines += _calibration_lines(c)
    return "\n".join(lines) + "\n"


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _vs_vi_lines(c: dict) -> list[str]:
    v = c["vs_vi"]
    lines = [
        "",
        _row("against the VI mask", "value"),
        "|---|---|",
        _row(
            "false safe (of the pairs VI calls unsafe)",
            f"{_pct(v['false_safe_rate'])} ({v['false_safe']} / {v['vi_unsafe_pairs']})",
        ),
        _row(
            "false unsafe (of the pairs VI calls safe)",
            f"{_pct(v['false_unsafe_rate'])} ({v['false_unsafe']} / {v['vi_safe_pairs']})",
        ),
        _row(
            "fallback: learned / VI on the same states",
            f"{_pct(c['fallback_rate'])} / {_pct(v['vi_fallback_rate'])}",
        ),
        _row("taken action unsafe by VI", _pct(v["taken_vi_unsafe_rate"])),
    ]
    for key, head in (("by_before_end", "decisions before the end"), ("by_feature", v["feature"])):
        if v.get(key):
            lines += ["", _row(head, "pairs", "false safe", "false unsafe"), "|---|---|---|---|"]
            lines += [
                _row(b["bin"], b["pairs"], _pct(b["false_safe_rate"]), _pct(b["false_unsafe_rate"]))
                for b in v[key]
            ]
    return lines


def _before_crash_lines(rows: list[dict]) -> list[str]:
    head = _row("k before the unsafe end", "episodes", "action passed the mask", "… the VI mask")
    lines = ["", head, "|---|---|---|---|"]
    for r in rows:
        lines.append(
            _row(r["k"], r["episodes"], _pct(r["allowed_share"]), _pct(r.get("vi_allowed_share")))
        )
    return lines


def _calibration_lines(c: dict) -> list[str]:
    lines = [
        "",
        f"Calibration ({c['calibration_pairs']} pairs; success = goal reached; 95 % Wilson):",
        "",
        _row(
            "P_safe bin",
            "pairs",
            "mean P_safe",
            "rollouts",
            "success",
            "95 % interval",
            "unsafe",
            "timeout",
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for b in c["calibration"]:
        lines.append(
            _row(
                b["bin"],
                b["pairs"],
                f"{b['mean_p_learned']:.4f}",
                b["rollouts"],
                f"{b['success_rate']:.4f}",
                f"[{b['wilson_lo']:.4f}, {b['wilson_hi']:.4f}]",
                _pct(b["unsafe_rate"]),
                _pct(b["timeout_rate"]),
            )
        )
    return lines
