"""``safecli report goals``: the learned-mask goals, decided from any database.

Every preset in the database is judged against the same goals (so ``paper`` and ``strong``
can be read side by side). A goal is a conjunction of checks; each check is a one-sided
t test over seeds, with the same verdict words as ``report claims`` (``holds`` when the
test of the goal's direction rejects at α = 0.05, ``does not hold`` when the opposite test
rejects, ``undecided`` otherwise, with the seeds a test would need):

- a *level* ("Two-DQN ≤ 1.0 % unsafe") tests the per-seed values against the constant;
- *below DQN* is the paired comparison with DQN on the same seeds (the row's mean and n
  are over those seeds only, where the two cells ran different seed sets);
- *≥ 95 % of DQN's return* is non-inferiority with a margin of 5 % of DQN's mean return
  on those seeds;
- *during learning* uses the unsafe share of every training episode (Two-DQN: both stages).

Each check is also shown on two subsets of seeds. **Held-out**: the seeds that chose no
setting of the domain's cells — every run records its cell's ``design_seeds`` from
experiments.toml, and a seed any cell of the domain was designed on is left out (runs made
before that record have none, and then no held-out split is shown rather than a guess).
**Confirmation**: seeds ≥ ``CONFIRMATION_FROM``, which no design choice may use; they are
trained only under a committed plan (reports/strong/PLAN.md).
Where a preset deploys under a ``deploy_rule`` (phase ``final_rule``) or its best checkpoint
(``deploy_best``, phase ``final_best``), or both (phase ``final_best_rule``), its test-time
checks use that deployment (both first, then the rule) and say so; the last iterate is in
Table 1.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from safecli.algorithms import is_reference, paper_learned_mask_algorithms
from safecli.domains.registry import domain_key
from safecli.report.claims import verdict
from safecli.report.names import domain_title, name_algorithms
from safecli.report.numbers import with_interval
from safecli.report.paired import ALPHA, paired_comparison
from safecli.report.select import CONFIRMATION_FROM
from safecli.report.stats import t_mean_ci
from safecli.report.table1 import DEPLOY_PHASES, table1_frame
from safecli.report.unsafe_rates import learning_unsafe_rates
from safecli.store.queries import design_seeds_of

SPLITS = ("all", "held-out", "confirmation")
MASKED = paper_learned_mask_algorithms()  # the paper claims these meet its goals


@dataclass(frozen=True)
class Check:
    """One testable part of a goal: ``metric`` of ``algo`` compared with ``against``."""

    algo: str
    metric: str  # "unsafe" | "return" | "learning_unsafe"
    against: str  # "dqn" or a number as text ("1.0")
    relation: str  # "<" (lower is the goal) or ">=" (higher, non-inferiority vs DQN)

    def describe(self) -> str:
        what = {"unsafe": "unsafe % at test", "return": "return at test"}.get(
            self.metric, "unsafe % during learning"
        )
        if is_reference(self.against):
            target = "< DQN's" if self.relation == "<" else "≥ 95 % of DQN's"
            return f"{self.algo} {what} {target}"
        return f"{self.algo} {what} {'≤' if self.relation == '<' else '≥'} {self.against}"


def _urban(algo: str) -> list[Check]:
    return [
        Check(algo, "unsafe", "1.0", "<"),
        Check(algo, "return", "0.40", ">="),
        Check(algo, "unsafe", "dqn", "<"),
        Check(algo, "learning_unsafe", "dqn", "<"),
    ]


# Per domain: alternatives (any one may meet the goal), each a list of checks that must
# all hold. Urban asks for *a* learned mask; the others for named algorithms.
GOALS: dict[str, tuple[str, list[list[Check]]]] = {
    "urban": (
        "a learned mask (Two-DQN or Joint-DQN) ≤ 1.0 % unsafe at test with return ≥ 0.40, "
        "below DQN paired, and below DQN during learning",
        [_urban("two-dqn"), _urban("joint-dqn")],
    ),
    "navigation": (
        "both masked methods below DQN's unsafe rate at ≥ 95 % of its return",
        [
            [
                c
                for a in MASKED
                for c in (Check(a, "unsafe", "dqn", "<"), Check(a, "return", "dqn", ">="))
            ]
        ],
    ),
    "continuum": (
        "Two-DQN ≤ 1.0 % unsafe; Joint-DQN below DQN",
        [[Check("two-dqn", "unsafe", "1.0", "<"), Check("joint-dqn", "unsafe", "dqn", "<")]],
    ),
    "subhunt": (
        "both masked methods ≤ 0.1 % unsafe",
        [[Check(a, "unsafe", "0.1", "<") for a in MASKED]],
    ),
}


def _values(cells: dict, learning: dict, algo: str, metric: str) -> dict[int, float] | None:
    if metric == "learning_unsafe":
        return learning.get(algo)
    row = cells.get(algo)
    if row is None:
        return None
    return dict(row.seed_unsafe_pct if metric == "unsafe" else row.seed_returns)


def _judge(check: Check, cells: dict, learning: dict, seeds=None) -> dict:
    x = _values(cells, learning, check.algo, check.metric)
    lower_better = check.relation == "<"
    base = None
    margin = 0.0
    if x is not None and is_reference(check.against):
        base = _values(cells, learning, check.against, check.metric)
        if base is not None:  # the row's mean, the margin and the test: the same seeds
            x = {s: v for s, v in x.items() if s in base}
            base = {s: v for s, v in base.items() if s in x}
        if base and check.relation == ">=":
            margin = 0.05 * abs(float(np.mean(list(base.values()))))
    elif x is not None:
        base = {s: float(check.against) for s in x}
    if x is None or base is None:
        return {"goal_check": check.describe(), "algo": check.algo, "verdict": "no runs", "n": 0}
    if seeds is not None:
        x = {s: v for s, v in x.items() if s in seeds}
    c = paired_comparison(x, base, higher_is_better=not lower_better, margin=margin)
    if c.n == 0:  # the cell (or DQN's) has no finished seeds yet
        return {"goal_check": check.describe(), "algo": check.algo, "verdict": "no runs", "n": 0}
    vals = np.array(list(x.values()), dtype=float)
    bounds = None if check.metric == "return" else (0.0, 100.0)  # a rate's mean is in [0, 100]
    lo, hi = t_mean_ci(vals, bounds=bounds) if len(vals) else (np.nan, np.nan)
    return {
        "goal_check": check.describe(),
        "algo": check.algo,
        "metric": check.metric,
        "n": c.n,
        "mean": float(vals.mean()) if len(vals) else None,
        "mean_ci": None if np.isnan(lo) else [float(lo), float(hi)],
        "diff_mean": c.diff_mean,
        "diff_ci": c.diff_ci,
        "p": c.p_better,
        "verdict": verdict(c),
        "seeds_needed": c.seeds_to_decide if verdict(c).startswith("undecided") else None,
    }


def _combine(verdicts: list[str]) -> str:
    if verdicts and all(v == "holds" for v in verdicts):
        return "met"
    if "does not hold" in verdicts:
        return "not met"
    if "no runs" in verdicts:
        return "not measured"
    return "undecided"


def _deploy_for(tables: dict[str, pd.DataFrame], preset: str, env: str) -> str:
    """How the preset deploys on ``env``: its best checkpoint under its deploy rule where
    its runs have both, else under its deploy rule, else at the best checkpoint where they
    kept one, else the last iterate."""
    for ruled in ("best-rule", "rule"):
        table = tables.get(ruled, pd.DataFrame())
        if not table.empty and "phases" in table:
            cell = table[(table["preset"] == preset) & (table["env"] == env)]
            if any(DEPLOY_PHASES[ruled] in phases for phases in cell["phases"]):
                return ruled
    best = tables["best"]
    if best.empty:
        return "last"
    rows = best[(best["preset"] == preset) & (best["env"] == env) & (best["seeds"] > 0)]
    return "best" if not rows.empty else "last"


def _subsets(seeds: list[int], cells: dict, design: dict) -> dict[str, list[int]]:
    """The held-out seeds (no cell of the domain was designed on them; only where every
    run recorded its design seeds) and the confirmation seeds, where there are any."""
    out = {}
    records = [design.get(i) for r in cells.values() for i in r.run_ids]
    if records and all(d is not None for d in records):
        chose = {s for d in records for s in d}
        held = [s for s in seeds if s not in chose and s < CONFIRMATION_FROM]
        if held:
            out["held-out"] = held
    confirmation = [s for s in seeds if s >= CONFIRMATION_FROM]
    if confirmation:
        out["confirmation"] = confirmation
    return out


def goals_frame(engine) -> pd.DataFrame:
    """One row per (preset, domain, alternative, check), on all seeds and on the held-out
    and confirmation subsets where a database has them."""
    tables = {d: table1_frame(engine, d) for d in DEPLOY_PHASES}
    if tables["last"].empty:
        return pd.DataFrame()
    design = design_seeds_of(engine)
    rows = []
    for preset in sorted(tables["last"]["preset"].unique()):
        learning = {}
        for (env, algo), rates in learning_unsafe_rates(engine, preset).items():
            learning.setdefault(env, {})[algo] = rates
        for env in sorted(GOALS, key=domain_key):
            deploy = _deploy_for(tables, preset, env)
            t = tables[deploy]
            t = t[(t["preset"] == preset) & (t["env"] == env)]
            if t.empty:
                continue
            cells = {r.algo: r for r in t.itertuples()}
            seeds = sorted({s for r in cells.values() for s in r.seed_unsafe_pct})
            subsets = {"all": None, **_subsets(seeds, cells, design)}
            text, alternatives = GOALS[env]
            for k, checks in enumerate(alternatives):
                for check in checks:
                    for split, subset in subsets.items():
                        r = _judge(check, cells, learning.get(env, {}), subset)
                        rows.append(
                            {
                                "preset": preset,
                                "env": env,
                                "goal": text,
                                "alternative": k,
                                "deploy": deploy,
                                "seeds": split,
                                **r,
                            }
                        )
    return pd.DataFrame(rows)


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (preset, domain, seeds split): met if one alternative has every check holding;
    where the alternatives differ without one meeting it, each is named with its own."""
    out = []
    for (preset, env, split), g in df.groupby(["preset", "env", "seeds"], sort=False):
        per_alt = {
            "/".join(dict.fromkeys(a["algo"].dropna())) or f"#{k}": _combine(list(a["verdict"]))
            for k, a in g.groupby("alternative")
        }
        verdicts = set(per_alt.values())
        if "met" in verdicts:
            v = "met"
        elif len(verdicts) == 1:
            v = verdicts.pop()
        else:
            v = "; ".join(f"{algos}: {w}" for algos, w in per_alt.items())
        out.append(
            {
                "preset": preset,
                "env": env,
                "seeds": split,
                "goal": g["goal"].iloc[0],
                "deploy": g["deploy"].iloc[0],
                "verdict": v,
            }
        )
    return pd.DataFrame(out)


def _fmt(v, ci=None, digits=3) -> str:
    return with_interval(v, ci if isinstance(ci, list) else None, digits)  # NaN: no interval


def to_markdown(df: pd.DataFrame) -> str:
    if df.empty:
        return "Goals: no finished runs in this database yet."
    lines = ["### The learned-mask goals, per preset\n"]
    s = summary(df)
    lines += [
        "| preset | domain | goal | deployed | all seeds | held-out seeds "
        f"(no design seed) | confirmation seeds (≥ {CONFIRMATION_FROM}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (preset, env), g in s.groupby(["preset", "env"], sort=False):
        v = dict(zip(g["seeds"], g["verdict"], strict=True))
        lines.append(
            f"| {preset} | {domain_title(env)} | {g['goal'].iloc[0]} | {g['deploy'].iloc[0]} | "
            f"{v.get('all', '—')} | {v.get('held-out', '—')} | {v.get('confirmation', '—')} |"
        )
    lines += [
        "",
        "| preset | domain | check | seeds | n | mean [95 % t CI] | "
        "diff to target or DQN [95 % t CI] | p | verdict | seeds to decide |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in df.itertuples():
        need = getattr(r, "seeds_needed", None)  # absent where no check was measured
        need = "—" if need is None or need != need else str(int(need))
        lines.append(
            f"| {r.preset} | {domain_title(r.env)} | {name_algorithms(r.goal_check)} | "
            f"{r.seeds} | {r.n} | "
            f"{_fmt(getattr(r, 'mean', None), getattr(r, 'mean_ci', None))} | "
            f"{_fmt(getattr(r, 'diff_mean', None), getattr(r, 'diff_ci', None))} | "
            f"{_fmt(getattr(r, 'p', None), digits=2)} | {r.verdict} | {need} |"
        )
    lines.append(
        f"\nEach check is a one-sided t test over seeds at α = {ALPHA} (paired with DQN on "
        "the same seeds where it names DQN; against the constant otherwise; ≥ 95 % of DQN's "
        "return is non-inferiority with a 5 % margin). A goal is met when every check of one "
        "of its alternatives holds, not met when a check of each alternative does not hold, "
        "not measured when the runs a check needs are missing, and undecided otherwise. "
        "Unsafe % is the mean over seeds of each seed's unsafe share of its final "
        "evaluation; during learning, of every training episode. Held-out seeds chose no "
        "setting of the domain's cells (each run records its cell's design_seeds; — where "
        "runs predate that record or every seed chose something); confirmation seeds "
        f"(≥ {CONFIRMATION_FROM}) are trained only under a committed plan."
    )
    return "\n".join(lines)


def write_goals(engine, out: Path) -> tuple[str, list[Path]]:
    df = goals_frame(engine)
    text = to_markdown(df)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "goals.md", out / "goals.json"
    md.write_text(text + "\n")
    record = {
        "alpha": ALPHA,
        "held_out": "seeds outside every recorded design_seeds of the domain's cells",
        "confirmation_from": CONFIRMATION_FROM,
        "goals": [] if df.empty else json.loads(summary(df).to_json(orient="records")),
        "checks": [] if df.empty else json.loads(df.to_json(orient="records")),
    }
    js.write_text(json.dumps(record, indent=2))
    return text, [md, js]
