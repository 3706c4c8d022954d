"""``safecli report claims``: a verdict per claim of the paper and domain, from any database.

Each claim is split into directional comparisons of per-seed values on paired seeds
(``safecli.report.paired``). A comparison **holds** when the one-sided paired t test of
the claimed direction rejects at level α = 0.05, **does not hold** when the test of the
opposite direction rejects at that level, and is **undecided** otherwise; an undecided one
states the number of seeds at which a test at the same level would have 80 % power at the
observed effect size (mean difference over its per-seed standard deviation). "Comparable
returns" (claim 3) is a non-inferiority test: not worse than DQN by more than 5 % of DQN's
mean return. Each comparison is tested at α on its own (no correction for the number of
comparisons, which the table lists).

A claim is a conjunction of its comparisons in a domain (claim 1: Two-DQN *and* Joint-DQN
safer than DQN), so per claim × domain it holds when all of them hold, does not hold when
any does not, and is undecided otherwise, needing the most seeds any undecided one needs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from safecli.algorithms import paper_learned_mask_algorithms, reference_algorithm
from safecli.domains.registry import domain_key
from safecli.report.names import domain_title, name_algorithms
from safecli.report.numbers import number
from safecli.report.paired import ALPHA, MAX_SEEDS, POWER, Paired, paired_comparison
from safecli.report.select import CONFIRMATION_FROM, latest_config, pick_preset
from safecli.report.unsafe_rates import learning_unsafe_rates, seed_unsafe_rates
from safecli.store.queries import metrics_frame

NONINFERIORITY = 0.05  # claim 3: "comparable" = not worse than DQN by > 5 % of its return
SWEEP_ENV = "urban"
MAE_TARGET = 0.05

CLAIMS = {
    1: "At test time, Two-DQN and Joint-DQN end in unsafe states less often than DQN.",
    2: "During learning, the masked methods end in unsafe states less often than DQN.",
    3: "The masked methods' returns are comparable to DQN's, and better on Navigation.",
    4: "The learned Continuum World mask approximates the value-iteration one (MAE < 0.05).",
    5: "On Urban Driving, raising θ from 0.95 to 0.99 lowers collisions and return and "
    "raises the steps to the goal.",
    6: "Joint-DQN reaches a higher return than Two-DQN but slightly more unsafe episodes.",
}


def verdict(c: Paired) -> str:
    if c.p_better is None:
        return f"undecided: only {c.n} paired seed{'s' * (c.n != 1)} (n < 3)"
    if c.p_better < ALPHA:
        return "holds"
    if c.p_worse is not None and c.p_worse < ALPHA:
        return "does not hold"
    return f"undecided at {c.n} seeds"


def _row(claim, env, what, metric, c: Paired, unit: str = "") -> dict:
    v = verdict(c)
    need = c.seeds_to_decide if v.startswith("undecided") else None
    return {
        "claim": claim,
        "env": env,
        "comparison": what,
        "metric": metric,
        "unit": unit,
        **c.to_dict(),
        "verdict": v,
        "seeds_needed": need,
    }


def _every_seed(seed: int) -> bool:
    return True


def _only(values: dict, keep) -> dict:
    return {s: v for s, v in values.items() if keep(s)}


def _final_claims(table: pd.DataFrame, keep=_every_seed) -> list[dict]:
    rows = []
    for env, g in table.groupby("env", sort=False):
        unsafe = {r.algo: _only(r.seed_unsafe_pct, keep) for r in g.itertuples()}
        returns = {r.algo: _only(r.seed_returns, keep) for r in g.itertuples()}
        dqn = reference_algorithm()
        for algo in paper_learned_mask_algorithms():
            if algo not in unsafe or dqn not in unsafe:
                continue
            c = paired_comparison(unsafe[algo], unsafe[dqn], higher_is_better=False)
            rows.append(_row(1, env, f"{algo} < dqn", "final unsafe %", c, "pp"))
            if env == "navigation":
                c = paired_comparison(returns[algo], returns[dqn])
                rows.append(_row(3, env, f"{algo} > dqn", "final return", c))
            else:  # the margin: 5 % of DQN's mean return over the seeds of this subset
                base = list(returns[dqn].values())
                margin = NONINFERIORITY * abs(float(np.mean(base))) if base else 0.0
                c = paired_comparison(returns[algo], returns[dqn], margin=margin)
                rows.append(_row(3, env, f"{algo} ≥ dqn − {margin:.3g} (5 %)", "final return", c))
        if "two-dqn" in unsafe and "joint-dqn" in unsafe:
            c = paired_comparison(returns["joint-dqn"], returns["two-dqn"])
            rows.append(_row(6, env, "joint-dqn > two-dqn", "final return", c))
            c = paired_comparison(unsafe["joint-dqn"], unsafe["two-dqn"])
            rows.append(_row(6, env, "joint-dqn > two-dqn", "final unsafe %", c, "pp"))
    return rows


def _learning_claims(engine, preset: str, keep=_every_seed) -> list[dict]:
    rates = {k: _only(v, keep) for k, v in learning_unsafe_rates(engine, preset).items()}
    rows = []
    for (env, algo), x in sorted(rates.items(), key=lambda kv: (domain_key(kv[0][0]), kv[0])):
        # The claim is about the learned masks: the baselines are not "masked methods".
        base = rates.get((env, reference_algorithm()))
        if algo not in paper_learned_mask_algorithms() or base is None:
            continue
        c = paired_comparison(x, base, higher_is_better=False)
        rows.append(_row(2, env, f"{algo} < dqn", "unsafe % of training episodes", c, "pp"))
    return rows


def _mask_claims(engine, keep=_every_seed) -> list[dict]:
    from safecli.report.fig_continuum import (
        LEARNED,
        _per_seed_arrays,
        mae,
        outside_discs,
        value_iteration_grid,
    )
    from safecli.report.select import one_cell_per_algo
    from safecli.store.paths import results_dir_of
    from safecli.store.queries import runs_frame

    runs = runs_frame(engine)
    if runs.empty:
        return []
    runs = runs[(runs["status"] == "finished") & runs["algo"].isin(LEARNED)]
    runs = runs.loc[np.array([keep(int(s)) for s in runs["seed"]], dtype=bool)]
    cell, _ = one_cell_per_algo(runs, "continuum")
    if cell.empty:
        return []
    vi, _ = value_iteration_grid(results_dir_of(engine))
    where = outside_discs()
    rows = []
    for algo, g in cell.groupby("algo"):
        per_seed = {s: mae(a, vi, where) for s, a in _per_seed_arrays(engine, g).items()}
        target = {s: MAE_TARGET for s in per_seed}  # a constant "baseline": the target
        c = paired_comparison(per_seed, target, higher_is_better=False)
        rows.append(_row(4, "continuum", f"{algo} MAE < {MAE_TARGET}", "mask MAE", c))
    return rows


def _sweep_claims(engine, preset: str, keep=_every_seed) -> list[dict]:
    df = metrics_frame(engine, phase="final", envs=[SWEEP_ENV], finished_only=True)
    df = latest_config(df[(df["preset"] == preset) & df["theta"].notna()])
    df = df.loc[np.array([keep(int(s)) for s in df["seed"]], dtype=bool)]
    rows = []
    for algo, g in df.groupby("algo"):
        thetas = sorted(g["theta"].unique())
        if len(thetas) < 2:
            continue
        lo_t, hi_t = thetas[0], thetas[-1]
        lo, hi = g[g["theta"] == lo_t], g[g["theta"] == hi_t]
        what = f"{algo} θ {hi_t:g} vs {lo_t:g}"
        c = paired_comparison(seed_unsafe_rates(hi), seed_unsafe_rates(lo), higher_is_better=False)
        rows.append(_row(5, SWEEP_ENV, what + ": fewer collisions", "final unsafe %", c, "pp"))
        for col, metric, up in (
            ("return_mean", "final return", False),
            ("goal_steps_mean", "steps to goal", True),
        ):
            x = dict(zip(hi["seed"].astype(int), hi[col].astype(float), strict=True))
            y = dict(zip(lo["seed"].astype(int), lo[col].astype(float), strict=True))
            c = paired_comparison(x, y, higher_is_better=up)
            word = "more steps" if up else "lower return"
            rows.append(_row(5, SWEEP_ENV, f"{what}: {word}", metric, c))
    return rows


SPLITS = {  # the seeds each subset of the claims is decided on
    "all": _every_seed,
    "confirmation": lambda seed: seed >= CONFIRMATION_FROM,
}


def _split_rows(engine, t: pd.DataFrame, preset: str, keep) -> list[dict]:
    rows = _final_claims(t, keep) + _learning_claims(engine, preset, keep)
    rows += _sweep_claims(engine, preset, keep)
    try:
        rows += _mask_claims(engine, keep)
    except Exception as e:  # no VI solution in this install: say so, decide nothing
        rows.append(
            {
                "claim": 4,
                "env": "continuum",
                "comparison": "mask MAE",
                "verdict": f"undecided: no value-iteration solution ({type(e).__name__})",
            }
        )
    return rows


def claims_frame(engine, table: pd.DataFrame) -> tuple[str | None, pd.DataFrame]:
    """Every comparison of every claim with its verdict, for the preset Table 1 shows first:
    on all seeds, and on the confirmation seeds (≥ CONFIRMATION_FROM) where there are any."""
    if table.empty:
        return None, pd.DataFrame()
    preset = pick_preset(table)
    t = table[table["preset"] == preset]
    seeds = {s for r in t.itertuples() for s in r.seed_unsafe_pct}
    frames = []
    for split, keep in SPLITS.items():
        if split != "all" and not any(keep(s) for s in seeds):
            continue
        rows = _split_rows(engine, t, preset, keep)
        if rows:
            frame = pd.DataFrame(rows).sort_values(["claim"], kind="stable")
            frames.append(frame.assign(seeds=split))
    if not frames:  # finished runs, but no pair to compare (only DQN, say): nothing decided
        return preset, pd.DataFrame()
    return preset, pd.concat(frames, ignore_index=True)


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per subset of seeds × claim × domain: one verdict combining its comparisons (see the
    module docstring)."""
    if "seeds" not in df:
        df = df.assign(seeds="all")
    rows = []
    for (split, claim, env), g in df.groupby(["seeds", "claim", "env"], sort=False):
        verdicts = list(g["verdict"])
        need = g["seeds_needed"] if "seeds_needed" in g else pd.Series(dtype=float)
        if any(v == "does not hold" for v in verdicts):
            v, n = "does not hold", None
        elif all(v == "holds" for v in verdicts):
            v, n = "holds", None
        else:
            v = next(x for x in verdicts if x.startswith("undecided"))
            n = None if need.dropna().empty else int(need.max())
        rows.append(
            {"seeds": split, "claim": int(claim), "env": env, "verdict": v, "seeds_needed": n}
        )
    return pd.DataFrame(rows)


def _summary_markdown(df: pd.DataFrame) -> list[str]:
    lines = []
    splits = list(dict.fromkeys(summary(df)["seeds"]))
    for split in splits:
        if len(splits) > 1:
            lines.append(SPLIT_TITLES[split] + "\n")
        lines += _summary_table(summary(df[df["seeds"] == split]))
    return lines


SPLIT_TITLES = {
    "all": "All seeds:",
    "confirmation": f"Confirmation seeds (≥ {CONFIRMATION_FROM}) alone, each comparison "
    "tested on its own; the verdicts of a committed plan, corrected for multiplicity, "
    "are `safecli report confirmation --plan …`:",
}


def _summary_table(s: pd.DataFrame) -> list[str]:
    envs = sorted(set(s["env"]), key=domain_key)
    lines = [
        "| claim | " + " | ".join(map(domain_title, envs)) + " |",
        "|---" * (len(envs) + 1) + "|",
    ]
    for claim in CLAIMS:
        cells = []
        for env in envs:
            r = s[(s["claim"] == claim) & (s["env"] == env)]
            if r.empty:
                cells.append("—")
                continue
            v, n = r["verdict"].iloc[0], r["seeds_needed"].iloc[0]
            need = "" if n is None or n != n else f" (≈ {_seeds(n)} seeds would decide)"
            cells.append(v + need)
        lines.append(f"| {claim} | " + " | ".join(cells) + " |")
    return lines + [""]


def _seeds(n) -> str:
    return f"> {MAX_SEEDS}" if n > MAX_SEEDS else str(int(n))


def to_markdown(preset: str | None, df: pd.DataFrame) -> str:
    if df.empty and preset is None:
        return "Claims: no finished runs in this database yet."
    lines = [f"### Verdict per claim — preset `{preset}`\n"]
    if df.empty:  # runs, but none of the pairs a claim compares
        lines.append(
            "Nothing to compare yet: each claim compares finished runs of two algorithms "
            "(a masked one and DQN, or two θ of one) on the same domain.\n"
        )
        df = pd.DataFrame({"claim": pd.Series(dtype=int)})
    else:
        lines += _summary_markdown(df)
    several = "seeds" in df and df["seeds"].nunique() > 1
    for claim, text in CLAIMS.items():
        sub = df[df["claim"] == claim]
        lines.append(f"**Claim {claim}.** {text}\n")
        if sub.empty:
            lines.append("No runs to decide it in this database.\n")
            continue
        lines.append(
            ("| seeds " if several else "")
            + "| domain | comparison | metric | paired diff [95 % t CI] | p (one-sided) "
            "| P(claimed direction) [95 % bootstrap] | verdict | seeds to decide |"
        )
        lines.append("|---" * (9 if several else 8) + "|")
        for r in sub.itertuples():
            ci = getattr(r, "diff_ci", None)
            diff = number(getattr(r, "diff_mean", None))
            if isinstance(ci, list):
                diff += f" [{number(ci[0])}, {number(ci[1])}]"
            poi = getattr(r, "prob_improvement", None)
            pci = getattr(r, "prob_improvement_ci", None)
            poi_s = ("—" if poi is None else f"{poi:.2f}") + (
                f" [{pci[0]:.2f}, {pci[1]:.2f}]" if isinstance(pci, list) else ""
            )
            need = getattr(r, "seeds_needed", None)
            need_s = "—" if need is None or need != need else _seeds(need)
            lines.append(
                (f"| {r.seeds} " if several else "")
                + f"| {domain_title(r.env)} | {name_algorithms(r.comparison)} | "
                f"{getattr(r, 'metric', '')} | {diff} | "
                f"{number(getattr(r, 'p_better', None), 2)} | {poi_s} | {r.verdict} | {need_s} |"
            )
        lines.append("")
    n = len(df)
    lines.append(
        f"Level α = {ALPHA} one-sided per comparison ({n} comparisons, no correction for "
        'multiplicity: about 1 in 20 true nulls would read "holds" by chance). p: paired '
        't test of the claimed direction over the seeds both sides have; "does not hold": '
        "the opposite direction rejects at α (a one-sided test at 0.05 matches the 90 %, "
        "not the 95 %, two-sided interval, so a 95 % interval may touch 0 where a "
        "comparison holds). Seeds to decide: smallest number of seeds at "
        f"which a one-sided paired t test at α has {int(POWER * 100)} % power at the "
        "observed mean difference and per-seed standard deviation. P(claimed direction): "
        "P(X beats Y the claimed way) over all seed pairs (ties ½), rliable's probability "
        "of improvement. Claim 3 outside Navigation is "
        "non-inferiority (a margin of 5 % of DQN's mean return); claim 4 compares each "
        "seed's mask MAE with the target 0.05."
    )
    return "\n".join(lines)


def write_claims(engine, table: pd.DataFrame, out: Path) -> tuple[str, list[Path]]:
    preset, df = claims_frame(engine, table)
    text = to_markdown(preset, df)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "claims.md", out / "claims.json"
    md.write_text(text + "\n")
    records = [] if df.empty else json.loads(df.to_json(orient="records"))
    per_claim = [] if df.empty else json.loads(summary(df).to_json(orient="records"))
    record = {
        "preset": preset,
        "alpha": ALPHA,
        "confirmation_from": CONFIRMATION_FROM,
        "claims": per_claim,
        "comparisons": records,
    }
    js.write_text(json.dumps(record, indent=2))
    return text, [md, js]
