"""``safecli report aggregate``: every algorithm over all domains at once, the rliable way.

From Table 1's per-seed final evaluations (same preset and θ choice as Table 1):

- the interquartile mean of the **normalised return** (0 = the uniformly random policy,
  1 = the best known return; ``safecli.report.reference`` states both per domain and where
  they come from) and of the **safe-episode rate** (1 − unsafe rate of the seed), each with
  a 95 % stratified bootstrap interval (seeds resampled within each domain);
- **performance profiles**: for every score τ the fraction of runs above τ, with the same
  bootstrap band (``aggregate.png``/``.pdf``);
- the **probability of improvement** of each algorithm over DQN, averaged over the domains
  both have, with its bootstrap interval.

An algorithm is aggregated over the domains it ran on (VI-DQN has no Navigation: no
model), listed beside it; domains without reference scores (highway-env) are left out.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from safecli.algorithms import is_reference, reference_algorithm
from safecli.report import aggregate_stats as ag
from safecli.report.names import domain_title
from safecli.report.names import label as display_name
from safecli.report.plotting import (
    ALGO_COLOUR,
    ALGO_LABEL,
    FigureResult,
    algo_sort_key,
    new_figure,
    no_data,
    save,
)
from safecli.report.reference import REFERENCES, normalise
from safecli.report.select import pick_preset

METRICS = {
    "return": ("normalised return", True),
    "safe": ("safe-episode rate", True),
}
CI_LABEL = "95 % stratified bootstrap interval (seeds resampled within each domain, 2000 resamples)"


def profile_taus(scores: dict[str, dict[str, dict]], metric: str, points: int = 301) -> np.ndarray:
    """Thresholds spanning every run's score (plus a margin), so no profile is cut off and
    the axis is not mostly empty."""
    values = np.concatenate([ag.pooled(s[metric]) for s in scores.values()])
    lo, hi = float(values.min()), float(values.max())
    pad = 0.05 * max(hi - lo, 1e-3)
    return np.linspace(lo - pad, hi + pad, points)


CAPTION = (
    "Performance profiles over all domains (rliable's run-score distributions): for every "
    "score τ, the fraction of runs (seed × domain) whose final score exceeds τ. Left: "
    "normalised return (0 = uniformly random policy, 1 = best known: VI optimum where a "
    "model of the reward exists); right: safe-episode rate (1 − unsafe rate of the seed). "
    f"Bands: {CI_LABEL}."
)


def scores_by_algo(table: pd.DataFrame) -> tuple[str | None, dict[str, dict[str, dict]]]:
    """(preset, algo → metric → domain → per-seed scores) from a Table 1 frame."""
    if table.empty:
        return None, {}
    preset = pick_preset(table)
    out: dict[str, dict[str, dict]] = {}
    for r in table[table["preset"] == preset].itertuples():
        if r.env not in REFERENCES or not r.seed_returns:
            continue
        seeds = sorted(r.seed_returns)
        ret = normalise(r.env, [r.seed_returns[s] for s in seeds])
        safe = 1 - np.array([r.seed_unsafe_pct[s] for s in seeds], dtype=float) / 100
        entry = out.setdefault(r.algo, {"return": {}, "safe": {}})
        entry["return"][r.env] = ret[np.isfinite(ret)]
        entry["safe"][r.env] = safe[np.isfinite(safe)]
    return preset, out


def aggregate_frame(table: pd.DataFrame) -> tuple[str | None, pd.DataFrame]:
    """One row per algorithm: IQMs with intervals and probabilities of improvement over DQN."""
    preset, scores = scores_by_algo(table)
    rows = []
    dqn = scores.get(reference_algorithm())
    for algo in sorted(scores, key=algo_sort_key):
        s = scores[algo]
        row = {"algo": algo, "preset": preset, "domains": sorted(s["return"])}
        row["runs"] = int(sum(len(v) for v in s["return"].values()))
        for m in METRICS:
            row[f"{m}_iqm"], row[f"{m}_iqm_ci"] = ag.iqm_with_ci(s[m])
            row[f"{m}_poi_dqn"] = row[f"{m}_poi_dqn_ci"] = None
            if dqn is not None and not is_reference(algo):
                row[f"{m}_poi_dqn"], row[f"{m}_poi_dqn_ci"] = ag.aggregate_poi_with_ci(s[m], dqn[m])
        rows.append(row)
    return preset, pd.DataFrame(rows)


def _ci(v, ci, digits=3) -> str:
    if v is None or v != v or not isinstance(ci, list):
        return "—"
    return f"{v:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def to_markdown(preset: str | None, df: pd.DataFrame) -> str:
    if df.empty:
        return "Aggregate: no finished runs in domains with reference scores yet."
    lines = [
        f"### Aggregate over domains — preset `{preset}`\n",
        "| algorithm | domains | runs | IQM normalised return | IQM safe-episode rate "
        "| P(better return than DQN) | P(safer than DQN) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in df.itertuples():
        lines.append(
            f"| {display_name(r.algo)} | {', '.join(map(domain_title, r.domains))} | {r.runs} | "
            f"{_ci(r.return_iqm, r.return_iqm_ci)}"
            f" | {_ci(r.safe_iqm, r.safe_iqm_ci)} | {_ci(r.return_poi_dqn, r.return_poi_dqn_ci, 2)}"
            f" | {_ci(r.safe_poi_dqn, r.safe_poi_dqn_ci, 2)} |"
        )
    lines += [
        "",
        f"Every interval: {CI_LABEL}.",
        "",
        "Reference scores (0 and 1 of the normalised return):",
        "",
    ]
    lines += [
        "| domain | random policy (0) | best known (1) | source of the best |",
        "|---|---|---|---|",
    ]
    for env, ref in REFERENCES.items():
        lines.append(
            f"| {domain_title(env)} | {ref.random:.4f} ± {ref.random_se:.4f} | {ref.best:.4f} "
            f"| {ref.best_source} |"
        )
    lines += [
        "",
        "Random policy: uniformly random actions under Table 1's evaluation protocol, "
        "100 000 episodes (± one standard error). IQM: mean of the middle 50 % of all runs "
        "pooled over the domains. P(better than DQN): P(X > Y) over all seed pairs of a "
        "domain (ties ½), averaged over the domains both algorithms have.",
    ]
    return "\n".join(lines)


def profile_figure(table: pd.DataFrame, out: Path) -> FigureResult:
    """Draw the performance profiles (aggregate.png/.pdf)."""
    preset, scores = scores_by_algo(table)
    fig, axes = new_figure(1, 2, 10.0, 4.0, layout="constrained")
    for ax, (m, (label, _)) in zip(axes[0], METRICS.items(), strict=True):
        if not scores:
            no_data(ax, "no finished runs in domains with reference scores")
            ax.set_title(label)
            continue
        taus = profile_taus(scores, m)
        for algo in sorted(scores, key=algo_sort_key):
            prof, lo, hi = ag.profile_with_ci(scores[algo][m], taus)
            colour = ALGO_COLOUR.get(algo, "black")
            n_dom = len(scores[algo][m])
            ax.step(
                taus,
                prof,
                where="post",
                color=colour,
                label=f"{ALGO_LABEL.get(algo, algo)} ({n_dom} domains)",
            )
            ax.fill_between(taus, lo, hi, step="post", color=colour, alpha=0.15, lw=0)
        ax.set_xlabel(f"{label} τ")
        ax.set_ylabel("fraction of runs with score > τ")
        ax.set_title(f"performance profile: {label}", fontsize=10)
        ax.grid(alpha=0.3)
    if scores:
        axes[0, 0].legend(fontsize=8)
    used = [i for ids in table.get("run_ids", []) for i in ids] if not table.empty else []
    notes = [] if scores else ["no finished runs in domains with reference scores"]
    return FigureResult(
        "aggregate", save(fig, out, "aggregate"), CAPTION, notes=notes, run_ids=sorted(set(used))
    )


def write_aggregate(table: pd.DataFrame, out: Path) -> tuple[str, list[Path], FigureResult]:
    """Write aggregate.md, aggregate.json and the profile figure; return (markdown, files, fig)."""
    preset, df = aggregate_frame(table)
    text = to_markdown(preset, df)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "aggregate.md", out / "aggregate.json"
    md.write_text(text + "\n")
    record = {
        "preset": preset,
        "interval": CI_LABEL,
        "references": {k: vars(v) for k, v in REFERENCES.items()},
        "algorithms": [] if df.empty else json.loads(df.to_json(orient="records")),
    }
    js.write_text(json.dumps(record, indent=2))
    fig = profile_figure(table, out)
    return text, [md, js], fig
