"""Table 1: final-evaluation return and unsafe percentage per domain × algorithm.

Each cell is the mean over seeds with a 95 % Student-t interval over seeds (none below 3
seeds); the unsafe % is the mean of per-seed rates, and each seed's rate also gets its
95 % Wilson interval. Every masked algorithm is compared with DQN of the same domain on
the per-seed differences of the seeds both have (``safecli.report.paired``): mean
difference with its t interval, one-sided paired t test, probability of improvement.
The unsafe rate of a seed is unsafe episodes / episodes that started outside a terminal
region (Continuum World's starts inside a disc are counted apart, as the spec chooses).
A cell whose seeds are not all finished, or whose runs evaluated fewer episodes than
configured, is marked partial.
Masked algorithms are shown at θ = 0.99 (the paper's) when several θ exist.
``deploy="best"`` shows the best checkpoint's final evaluation (phase ``final_best``, runs
with ``deploy_best``) instead of the last iterate's; ``deploy="rule"`` the last iterate
under the preset's ``deploy_rule`` (phase ``final_rule``), and every run without one as
it was trained — so DQN stays the paired baseline; ``deploy="best-rule"`` the best
checkpoint under the deploy rule (phase ``final_best_rule``), and every run without one
at its best checkpoint.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

import numpy as np
import pandas as pd

from safecli.algorithms import ALGORITHMS, in_table1, is_reference, table_key, table_order
from safecli.core.metrics import unsafe_pct
from safecli.domains.registry import domain_key
from safecli.report.names import domain_title, label
from safecli.report.paired import paired_comparison
from safecli.report.select import pick_theta
from safecli.report.stats import (
    MEAN_CI_LABEL,
    MEAN_CI_METHOD,
    MIN_SEEDS,
    TOO_FEW,
    mean_ci,
    wilson_interval,
)
from safecli.store.queries import metrics_frame, runs_frame

# Shown beside Table 1, not in it (the algorithm table's `in_table1`): the tabular
# learner checks Theorem 1 on Sub Hunt, it is not a deep-RL competitor (its rows stay
# in the JSON and CSV).


DEPLOY_PHASES = {
    "last": "final",
    "best": "final_best",
    "rule": "final_rule",
    "best-rule": "final_best_rule",
}
# A deployment under a deploy rule shows a run without one as the same network unruled.
UNRULED = {"rule": "last", "best-rule": "best"}
# Said in Table 1's title (markdown and terminal).
DEPLOY_TITLE = {
    "best": " (best checkpoint deployed)",
    "best-rule": " (best checkpoint deployed, under the preset's deploy rule)",
}


def deployed_finals(engine, deploy: str) -> pd.DataFrame:
    """The final-evaluation rows of ``deploy``; under a rule ("rule", "best-rule"), a run
    without a deploy rule contributes its row of the same network without one."""
    finals = metrics_frame(engine, phase=DEPLOY_PHASES[deploy])
    if deploy in UNRULED:
        plain = metrics_frame(engine, phase=DEPLOY_PHASES[UNRULED[deploy]])
        finals = pd.concat([finals, plain[~plain["run_id"].isin(finals["run_id"])]])
    return finals


# The algorithms Table 1 (and the reports built on it) show; None: every one stored.
_SHOWN: ContextVar[frozenset[str] | None] = ContextVar("table1_algorithms", default=None)


@contextmanager
def showing(algos: Iterable[str] | None) -> Iterator[None]:
    """Within the block, Table 1 keeps only ``algos`` (None: all). Algorithms the table
    does not know (stored runs of a removed one) are always kept: nothing vanishes."""
    token = _SHOWN.set(None if algos is None else frozenset(algos))
    try:
        yield
    finally:
        _SHOWN.reset(token)


def table1_frame(engine, deploy: str = "last") -> pd.DataFrame:
    """Long table: one row per (preset, env, algo) with means, intervals and counts."""
    finals = deployed_finals(engine, deploy)
    runs = runs_frame(engine, with_config=True)
    shown = _SHOWN.get()
    if shown is not None and not runs.empty:
        runs = runs[runs["algo"].isin(shown) | ~runs["algo"].isin(list(ALGORITHMS))]
    if runs.empty:
        return pd.DataFrame()
    rows = []
    for (preset, env, algo), all_runs in runs.groupby(["preset", "env", "algo"]):
        cell_runs = pick_theta(all_runs)
        # Failed runs the cell does not show (another configuration's): listed apart.
        hidden = all_runs[
            (all_runs["status"] == "failed") & ~all_runs["run_id"].isin(cell_runs["run_id"])
        ]
        cell = finals[finals["run_id"].isin(cell_runs["run_id"])]
        cell = cell[cell["status"] == "finished"]
        expected = _expected_final_episodes(cell_runs)
        n_decided = cell["episodes"] - cell["started_terminal"]
        pcts = unsafe_pct(cell["unsafe"], cell["episodes"], cell["started_terminal"])
        returns = cell["return_mean"].to_numpy(dtype=float)
        wilson = [
            [round(100 * a, 3), round(100 * b, 3)]
            for a, b in (
                wilson_interval(int(u), int(n))
                for u, n in zip(cell["unsafe"], n_decided, strict=True)
            )
        ]
        partial = len(cell) < len(cell_runs) or (
            expected is not None and (cell["episodes"] < expected).any()
        )
        theta = cell_runs["theta"].dropna().unique()
        rows.append(
            {
                "preset": preset,
                "env": env,
                "algo": algo,
                "theta": float(theta[0]) if len(theta) else None,
                "return_mean": float(np.mean(returns)) if len(returns) else None,
                "return_ci": mean_ci(returns),
                "unsafe_pct": float(np.nanmean(pcts)) if len(pcts) else None,
                "unsafe_ci": mean_ci(pcts, (0.0, 100.0)),
                "ci_method": MEAN_CI_METHOD,
                "unsafe_wilson_per_seed": wilson,
                "seeds": int(len(cell)),
                "seeds_planned": int(len(cell_runs)),
                "episodes": int(cell["episodes"].sum()),
                "partial": bool(partial),
                "run_ids": [int(i) for i in cell_runs["run_id"]],
                "seed_returns": dict(zip(cell["seed"].astype(int), returns.tolist(), strict=True)),
                "seed_unsafe_pct": dict(zip(cell["seed"].astype(int), pcts.tolist(), strict=True)),
                "failed_other_config": [int(i) for i in hidden["run_id"]],
                "mask_fallback_rate": _mean_or_none(cell["mask_fallback_rate"]),
                # Environment steps a seed of the cell trained for, all stages together
                # (Two-DQN's two stages: methods are compared at these sample counts).
                "env_steps": int(cell_runs["total_steps"].max()),
                "deploy": deploy,
            }
        )
        if deploy in UNRULED:  # whether any of the cell's runs had a deploy rule
            rows[-1]["phases"] = sorted(set(cell["phase"]))
    _add_comparisons(rows)
    df = pd.DataFrame(rows)
    df["_e"] = df["env"].map(domain_key)
    df["_a"] = df["algo"].map(table_key)
    return df.sort_values(["preset", "_e", "_a"]).drop(columns=["_e", "_a"]).reset_index(drop=True)


def _steps_note(p: pd.DataFrame) -> str:
    """Each cell's environment steps per seed (all stages), one domain after another."""
    parts = []
    for env, g in p.groupby("env", sort=False):
        by_algo = {r.algo: r.env_steps for r in g.itertuples()}
        cells = ", ".join(
            f"{label(a)} {by_algo[a]:,}".replace(",", " ") for a in table_order(list(by_algo))
        )
        parts.append(f"{domain_title(env)}: {cells}")
    return "Environment steps per seed, all stages: " + "; ".join(parts) + "."


def _mean_or_none(values: pd.Series) -> float | None:
    values = pd.to_numeric(values, errors="coerce").dropna()
    return float(values.mean()) if len(values) else None


def flag_notes(preset: str, p: pd.DataFrame) -> list[str]:
    """The notes a preset's table carries: a smoke-test preset, masks that fall back."""
    from safecli.core.result_flags import fallback_note, mask_falls_back, smoke_note

    falling = [
        f"{label(r.algo)} on {domain_title(r.env)} ({100 * r.mask_fallback_rate:.0f} %)"
        for r in p.itertuples()
        if mask_falls_back(getattr(r, "mask_fallback_rate", None))
    ]
    return [n for n in (smoke_note(preset), fallback_note(falling)) if n]


def _scaled(ci, factor: float):
    return None if ci is None else [factor * v for v in ci]


COMPARISON_KEYS = [
    f"{m}_{k}"
    for m in ("return", "unsafe")
    for k in ("diff_dqn", "diff_dqn_ci", "p_better_than_dqn", "poi_dqn", "poi_dqn_ci")
]


def _add_comparisons(rows: list[dict]) -> None:
    """Per row: the paired difference to DQN of the same preset and domain (None for DQN)."""
    dqn = {(r["preset"], r["env"]): r for r in rows if is_reference(r["algo"])}
    for r in rows:
        base = dqn.get((r["preset"], r["env"]))
        for k in COMPARISON_KEYS:
            r[k] = None
        if base is None or is_reference(r["algo"]):
            continue
        for metric, col, better_high in (
            ("return", "seed_returns", True),
            ("unsafe", "seed_unsafe_pct", False),
        ):
            c = paired_comparison(r[col], base[col], higher_is_better=better_high)
            r[f"{metric}_diff_dqn"] = c.diff_mean
            r[f"{metric}_diff_dqn_ci"] = c.diff_ci
            r[f"{metric}_p_better_than_dqn"] = c.p_better
            r[f"{metric}_poi_dqn"] = c.prob_improvement
            r[f"{metric}_poi_dqn_ci"] = c.prob_improvement_ci


def _expected_final_episodes(cell_runs: pd.DataFrame) -> int | None:
    try:
        return min(json.loads(c)["train"]["final_episodes"] for c in cell_runs["config_json"])
    except (KeyError, TypeError, ValueError):
        return None


def _has(value) -> bool:
    return value is not None and not (isinstance(value, float) and np.isnan(value))


def _num(value, digits: int) -> str:
    return f"{value:.{digits}f}" if _has(value) else "--"


FEW_MARK = "†"  # after a mean with no interval because it has under 3 seeds
FEW_NOTE = f"{FEW_MARK} {TOO_FEW} seeds: no interval."


def _fmt(mean, ci, digits: int, seeds: int | None = None) -> str:
    if mean is None or (isinstance(mean, float) and np.isnan(mean)):
        return "—"
    if ci is None and seeds is not None and seeds < MIN_SEEDS:
        return f"{mean:.{digits}f}{FEW_MARK}"
    if ci is None or ci[0] == ci[1]:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def to_markdown(df: pd.DataFrame) -> str:
    """The paper's layout: a row per domain, return and unsafe % per algorithm; best in bold."""
    if df.empty:
        return "Table 1: no finished runs in this database yet."
    out = []
    for preset, p in df.groupby("preset", sort=False):
        aside = p[~p["algo"].map(in_table1)]
        p = p[p["algo"].map(in_table1)]
        algos = table_order(p["algo"])
        best = DEPLOY_TITLE.get(p["deploy"].iloc[0], "")
        out.append(f"### Table 1 — preset `{preset}`{best}\n")
        out += [f"**{note}**\n" for note in flag_notes(preset, p)]
        header = ["domain"] + [f"return: {label(a)}" for a in algos]
        header += [f"unsafe %: {label(a)}" for a in algos]
        out.append("| " + " | ".join(header) + " |")
        out.append("|" + "---|" * len(header))
        for env, g in p.groupby("env", sort=False):
            by_algo = {r.algo: r for r in g.itertuples()}
            complete = [r for r in by_algo.values() if not r.partial and r.return_mean is not None]
            best_ret = max((r.return_mean for r in complete), default=None)
            best_uns = min(
                (r.unsafe_pct for r in complete if r.unsafe_pct is not None), default=None
            )
            cells_ret, cells_uns = [], []
            for a in algos:
                r = by_algo.get(a)
                if r is None:
                    cells_ret.append("n/a")
                    cells_uns.append("n/a")
                    continue
                mark = " (partial)" if r.partial else ""
                tag = f" ({r.seeds}×{r.episodes // max(1, r.seeds)})"
                ret = _fmt(r.return_mean, r.return_ci, 3, r.seeds)
                uns = _fmt(r.unsafe_pct, r.unsafe_ci, 2, r.seeds)
                if best_ret is not None and r.return_mean == best_ret and not r.partial:
                    ret = f"**{ret}**"
                if best_uns is not None and r.unsafe_pct == best_uns and not r.partial:
                    uns = f"**{uns}**"
                cells_ret.append(ret + tag + mark)
                cells_uns.append(uns + mark)
            out.append("| " + " | ".join([domain_title(env), *cells_ret, *cells_uns]) + " |")
        thetas = sorted(
            {f"{label(r.algo)} θ = {r.theta:g}" for r in p.itertuples() if _has(r.theta)}
        )
        if thetas:
            out.append("\nMasked algorithms at " + "; ".join(thetas) + ".")
        out.append("\n" + _steps_note(p))
        if not aside.empty:
            out.append("\n" + aside_note(aside))
        failed = [
            f"{r.env}/{r.algo}: runs {', '.join(map(str, r.failed_other_config))}"
            for r in p.itertuples()
            if r.failed_other_config
        ]
        if failed:
            out.append(
                "\nFailed runs of another configuration, not shown (`safecli runs list "
                "--status failed`; `runs retry` or `runs rm`): " + "; ".join(failed) + "."
            )
        out.append("")
    if FEW_MARK in "\n".join(out):
        out.append(FEW_NOTE)
    out.append(
        f"Mean over seeds [{MEAN_CI_LABEL}]; (seeds×episodes per seed). Return: "
        "discounted, γ of the domain. Unsafe %: mean over seeds of per-seed rates (unsafe "
        "episodes over episodes not started in a terminal region). Bold: best complete "
        "cell of the row. `--format json` adds each masked algorithm's paired difference "
        "to DQN (same seeds), its one-sided test and the probability of improvement."
    )
    return "\n".join(out)


def aside_note(aside: pd.DataFrame) -> str:
    """The non-competing learners' numbers, as a sentence below the table."""
    cells = [
        f"{label(r.algo)} on {domain_title(r.env)}: "
        f"return {_fmt(r.return_mean, r.return_ci, 3, r.seeds)}, "
        f"unsafe {_fmt(r.unsafe_pct, r.unsafe_ci, 2, r.seeds)} % ({r.seeds} seeds)"
        + (" (partial)" if r.partial else "")
        for r in aside.itertuples()
    ]
    return (
        "Not a competitor, shown apart (tabular Q-learning of P_safe, the check of "
        "Theorem 1): " + "; ".join(cells) + "."
    )


JSON_KEYS = [
    "env",
    "algo",
    "return_mean",
    "return_ci",
    "unsafe_pct",
    "unsafe_ci",
    "seeds",
    "episodes",
    "preset",
    "theta",
    "partial",
    "seeds_planned",
    "unsafe_wilson_per_seed",
    "ci_method",
    *COMPARISON_KEYS,
    "seed_returns",
    "seed_unsafe_pct",
    "deploy",
]


def to_json(df: pd.DataFrame) -> str:
    records = [] if df.empty else json.loads(df[JSON_KEYS].to_json(orient="records"))
    return json.dumps(records, indent=2)


def _digits(col: str) -> int | None:
    """Decimals a column is written with: Markdown's (return 3, unsafe % 2, probabilities
    2) — more would be digits the intervals over seeds do not support."""
    if col.startswith("return"):
        return 3
    if col.startswith("unsafe") or col.startswith("seed_unsafe"):
        return 2
    if col == "seed_returns":
        return 3
    return None


def _rounded(value, digits: int | None):
    """``value`` (a number, list or dict of numbers) rounded to ``digits``."""
    if digits is None or value is None:
        return value
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v, digits) for v in value]
    if isinstance(value, float):
        return None if np.isnan(value) else round(value, digits)
    return value


def _csv_cell(value, digits: int | None) -> str:
    """One CSV cell: empty for a missing value (never ``null``/``nan``), a list or dict as
    JSON, a number rounded."""
    value = _rounded(value, digits)
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return value


def to_csv(df: pd.DataFrame) -> str:
    if df.empty:
        return ",".join(JSON_KEYS) + "\n"  # the header alone: an empty table, still a CSV
    flat = df.copy().astype(object)
    for col in flat.columns:
        digits = 4 if col.endswith("p_better_than_dqn") else _digits(col)
        if col.endswith("poi_dqn") or col.endswith("poi_dqn_ci"):
            digits = 2
        flat[col] = [_csv_cell(v, digits) for v in flat[col]]
    return flat.to_csv(index=False, lineterminator="\n")


def _tex(text: str) -> str:
    """``text`` as LaTeX text: a display name may hold a special character ("tabular P_safe")."""
    for char in "&%$#_{}":
        text = text.replace(char, "\\" + char)
    return text


def to_latex(df: pd.DataFrame) -> str:
    if df.empty:
        return "% Table 1: no finished runs"
    lines = [
        r"\begin{tabular}{llrrrr}",
        r"\toprule",
        r"domain & algorithm & return & 95\% CI & unsafe \% & 95\% CI \\",
        r"\midrule",
    ]
    for r in df.itertuples():
        rc = r.return_ci or [None] * 2
        uc = r.unsafe_ci or [None] * 2
        part = r"$^\dagger$" if r.partial else ""
        lines.append(
            f"{_tex(domain_title(r.env))} & {_tex(label(r.algo))}{part} & "
            f"{_num(r.return_mean, 3)} & [{_num(rc[0], 3)}, {_num(rc[1], 3)}] & "
            f"{_num(r.unsafe_pct, 2)} & [{_num(uc[0], 2)}, {_num(uc[1], 2)}] \\\\"
        )
    lines += [r"\bottomrule", r"\end{tabular}"]
    lines.append(f"% CI: {MEAN_CI_LABEL}; unsafe %: mean of per-seed rates")
    return "\n".join(lines)
