"""``safecli report mask-rules``: kept policies deployed under other mask rules and θs
(what ``safecli evaluate --mask-rule … --theta …`` stored in the ``evaluations`` table),
each against the paper's rule at a baseline θ on the same networks and the same episodes.

Per (preset, algorithm, trained θ, rule, θ): the seeds, the mean over seeds of the unsafe
% (of episodes not started in a terminal region), of the return and of the fallback rate,
with 95 % Student-t intervals; then the paired difference to the absolute rule at the
baseline θ, seed by seed on the seeds both have (same network, same evaluation stream and
episode count): its mean with a Student-t interval, and how many seeds were safer. An
evaluation stored without a rule ran under the run's own (``algo_settings.mask_rule``).
Each cell shows its newest configuration's runs (`select.latest_config`); where one run
holds the same evaluation twice, the first stored counts.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from safecli.algorithms import DEPLOY_RULES
from safecli.core.metrics import unsafe_pct
from safecli.report.numbers import number, with_interval
from safecli.report.paired import paired_comparison
from safecli.report.select import PAPER_THETA, latest_config
from safecli.report.stats import MEAN_CI_LABEL, mean_ci
from safecli.store.queries import evaluations_with_runs

BASELINE_RULE = "absolute"  # the paper's rule (eq. 4-5)
CELL = ["preset", "algo", "trained_theta"]
PER_SEED_COLUMNS = [*CELL, "rule", "theta", "seed", "unsafe_pct", "return_mean", "fallback_rate"]


class NoEvaluations(ValueError):
    """Nothing stored for the selection: the evaluations are yet to be made."""


class AmbiguousEvaluations(ValueError):
    """Evaluations of several episode counts or streams: pairing needs one."""


def own_rule(config_json: str) -> str:
    """The mask rule a run trained and deployed with (a stored configuration leaves out
    a knob at its default, the paper's rule)."""
    return json.loads(config_json).get("algo_settings", {}).get("mask_rule", BASELINE_RULE)


def per_seed(
    engine,
    env: str,
    *,
    algos: list[str] | None = None,
    presets: list[str] | None = None,
    seeds: list[int] | None = None,
    episodes: int | None = None,
    eval_seed: int | None = None,
    checkpoint: str = "last",
) -> tuple[pd.DataFrame, dict]:
    """One row per seed of each (cell, rule, θ) evaluated (`PER_SEED_COLUMNS`), and what
    was chosen: ``episodes``, ``eval_seed`` and ``older_runs`` (runs of an older
    configuration left out). `NoEvaluations` or `AmbiguousEvaluations` otherwise."""
    ev = evaluations_with_runs(engine, envs=[env])
    ev = ev[ev["theta"].notna() & (ev["status"] == "finished")]  # θ: a masked policy
    ev = ev[ev["checkpoint"].fillna("last") == checkpoint]  # NULL: the last iterate
    for column, wanted in (("algo", algos), ("preset", presets), ("seed", seeds)):
        if wanted:
            ev = ev[ev[column].isin(wanted)]
    if episodes is not None:
        ev = ev[ev["episodes"] == episodes]
    if eval_seed is not None:
        ev = ev[ev["eval_seed"] == eval_seed]
    if ev.empty:
        raise NoEvaluations(
            f"no evaluations of {env}'s kept {checkpoint} policies under θ match; make them "
            f"with: safecli evaluate --env {env} --mask-rule {','.join(DEPLOY_RULES)} "
            f"--theta {PAPER_THETA},0.999"
        )
    streams = sorted(set(zip(ev["episodes"], ev["eval_seed"], strict=True)))
    if len(streams) > 1:
        found = ", ".join(f"{n} episodes on stream {s}" for n, s in streams)
        raise AmbiguousEvaluations(
            f"{env}: evaluations of several sizes or streams ({found}); pick one with "
            "--episodes N and --eval-seed S"
        )
    runs = ev.drop_duplicates("run_id")
    newest = latest_config(runs.assign(theta=runs["run_theta"]))  # per cell, as figures do
    older = runs["run_id"].nunique() - newest["run_id"].nunique()
    ev = ev[ev["run_id"].isin(newest["run_id"])]
    ev = ev.assign(rule=ev["mask_rule"].fillna(ev["config_json"].map(own_rule)))
    ev = ev.sort_values("evaluation_id").drop_duplicates(["run_id", "rule", "theta"])
    frame = pd.DataFrame(
        {
            "preset": ev["preset"],
            "algo": ev["algo"],
            "trained_theta": ev["run_theta"].astype(float),
            "rule": ev["rule"],
            "theta": ev["theta"].astype(float),
            "seed": ev["seed"].astype(int),
            "unsafe_pct": unsafe_pct(ev["unsafe"], ev["episodes"], ev["started_terminal"]),
            "return_mean": ev["return_mean"].astype(float),
            "fallback_rate": ev["mask_fallback_rate"].astype(float),
        },
        columns=PER_SEED_COLUMNS,
    )
    (n, s) = streams[0]
    return frame.reset_index(drop=True), {
        "episodes": int(n),
        "eval_seed": int(s),
        "older_runs": int(older),
    }


def _rule_order(rule: str) -> int:
    return DEPLOY_RULES.index(rule) if rule in DEPLOY_RULES else len(DEPLOY_RULES)


def _mean(values: pd.Series) -> float | None:
    x = values.to_numpy(dtype=float)
    return float(np.nanmean(x)) if np.isfinite(x).any() else None


def grid_table(df: pd.DataFrame, baseline_theta: float = PAPER_THETA) -> list[dict]:
    """Per (cell, rule, θ) of `per_seed`'s frame: means over seeds with intervals, and the
    paired differences to the cell's absolute rule at ``baseline_theta`` (None where the
    row is that baseline or the cell has none)."""
    rows = []
    for cell, c in df.groupby(CELL, sort=True, dropna=False):
        at_base = (c["rule"] == BASELINE_RULE) & np.isclose(c["theta"], baseline_theta)
        base = c[at_base].set_index("seed")
        c = c.assign(order=c["rule"].map(_rule_order))
        for (_, rule, theta), g in c.groupby(["order", "rule", "theta"], sort=True):
            g = g.set_index("seed").sort_index()
            is_base = rule == BASELINE_RULE and bool(np.isclose(theta, baseline_theta))
            row = {
                **dict(zip(CELL, cell, strict=True)),
                "rule": rule,
                "theta": float(theta),
                "seeds": [int(s) for s in g.index],
                "unsafe_pct": _mean(g["unsafe_pct"]),
                "unsafe_pct_ci": mean_ci(g["unsafe_pct"], bounds=(0.0, 100.0)),
                "return_mean": _mean(g["return_mean"]),
                "return_ci": mean_ci(g["return_mean"]),
                "fallback_rate": _mean(g["fallback_rate"]),
                "baseline": is_base,
                **_paired(g, None if is_base or base.empty else base),
            }
            rows.append(row)
    for row in rows:  # NaN (no θ of an unmasked run) reads as JSON null
        row["trained_theta"] = None if pd.isna(row["trained_theta"]) else row["trained_theta"]
    return rows


def _paired(g: pd.DataFrame, base: pd.DataFrame | None) -> dict:
    """The row's paired differences to the baseline rows (seed-indexed), or Nones."""
    if base is None:
        keys = ("d_unsafe_pp", "d_unsafe_pp_ci", "p_safer", "seeds_paired", "seeds_safer")
        return dict.fromkeys((*keys, "d_return", "d_return_ci"))
    du = paired_comparison(
        g["unsafe_pct"].to_dict(), base["unsafe_pct"].to_dict(), higher_is_better=False
    )
    dr = paired_comparison(g["return_mean"].to_dict(), base["return_mean"].to_dict())
    x, y = g["unsafe_pct"], base["unsafe_pct"]
    shared = [s for s in x.index if s in y.index and np.isfinite(x[s]) and np.isfinite(y[s])]
    return {
        "d_unsafe_pp": du.diff_mean,
        "d_unsafe_pp_ci": du.diff_ci,
        "p_safer": du.p_better,
        "seeds_paired": du.n,
        "seeds_safer": int(sum(x[s] < y[s] for s in shared)),
        "d_return": dr.diff_mean,
        "d_return_ci": dr.diff_ci,
    }


def _theta(value: float | None) -> str:
    return "—" if value is None else f"{value:g}"  # 0.9999 is not 1.000


def markdown(rows: list[dict], env: str, chosen: dict, baseline_theta: float) -> str:
    network = "best checkpoint" if chosen.get("checkpoint") == "best" else "last iterate"
    lines = [
        f"### {env}: mask rules × θ at deployment ({network}; {chosen['episodes']} episodes "
        f"per seed on evaluation stream {chosen['eval_seed']})",
        "",
        "| preset | algo | trained θ | rule | θ | seeds | unsafe % | return | fallback % "
        "| Δ unsafe pp | safer seeds | Δ return |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        fallback = None if r["fallback_rate"] is None else 100 * r["fallback_rate"]
        if r["baseline"]:
            paired = ["baseline", "—", "baseline"]
        elif r["seeds_paired"] is None:
            paired = ["—", "—", "—"]
        else:
            paired = [
                with_interval(r["d_unsafe_pp"], r["d_unsafe_pp_ci"], signed=True),
                f"{r['seeds_safer']}/{r['seeds_paired']}",
                with_interval(r["d_return"], r["d_return_ci"], signed=True),
            ]
        cells = [
            r["preset"],
            r["algo"],
            _theta(r["trained_theta"]),
            r["rule"],
            _theta(r["theta"]),
            str(len(r["seeds"])),
            with_interval(r["unsafe_pct"], r["unsafe_pct_ci"]),
            with_interval(r["return_mean"], r["return_ci"]),
            number(fallback),
            *paired,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n" + "\n\n".join(footer(rows, chosen, baseline_theta))


def footer(rows: list[dict], chosen: dict, baseline_theta: float) -> list[str]:
    """What each column and each interval is, and what the table leaves out."""
    base = f"the {BASELINE_RULE} rule (the paper's) at θ = {baseline_theta:g}"
    lines = [
        "Unsafe %: of the episodes that did not start in a terminal region, per seed; "
        "return and fallback % (the decisions where the rule fell back: absolute, no action "
        "reached θ; budget, the budget was spent; relative never falls back) likewise; "
        "each the mean over seeds.",
        f"Δ: the row minus {base}, seed by seed on the same network and the same episodes, "
        "over the seeds both have; safer seeds: of those, the seeds where the row's unsafe % "
        "is lower.",
        f"Each [a, b] is a {MEAN_CI_LABEL}; for Δ, of the mean paired difference (not clipped).",
    ]
    missing = sorted(
        {
            f"{r['preset']} {r['algo']} (trained θ {_theta(r['trained_theta'])})"
            for r in rows
            if not r["baseline"] and r["seeds_paired"] is None
        }
    )
    if missing:
        lines.append(f"No Δ without {base} evaluated: {', '.join(missing)}.")
    if chosen.get("older_runs"):
        lines.append(
            f"Left out: the evaluations of {chosen['older_runs']} run(s) of an older "
            "configuration of their cell (each cell shows its newest configuration)."
        )
    return lines


def mask_rule_report(
    engine,
    env: str,
    *,
    baseline_theta: float = PAPER_THETA,
    checkpoint: str = "last",
    as_json: bool = False,
    **selection,
) -> str:
    """The Markdown table (or JSON) of `grid_table` over `per_seed`'s evaluations;
    ``selection``: its ``algos``, ``presets``, ``seeds``, ``episodes``, ``eval_seed``."""
    df, chosen = per_seed(engine, env, checkpoint=checkpoint, **selection)
    chosen["checkpoint"] = checkpoint
    rows = grid_table(df, baseline_theta)
    if not as_json:
        return markdown(rows, env, chosen, baseline_theta)
    payload = {
        "report": "mask-rules",
        "env": env,
        "deploy": checkpoint,
        "episodes": chosen["episodes"],
        "eval_seed": chosen["eval_seed"],
        "baseline": {"rule": BASELINE_RULE, "theta": baseline_theta},
        "interval": MEAN_CI_LABEL,
        "older_runs_left_out": chosen["older_runs"],
        "rows": rows,
    }
    return json.dumps(payload, indent=2, default=float)
