"""``safecli report confirmation --plan FILE``: a pre-registered analysis, run as written.

A *plan* (a TOML file, committed before any of its seeds is trained) fixes everything an
analysis could otherwise choose after seeing the data: the preset, the seeds, the cells,
every check (metric, direction, baseline or level, margin), the level α, the correction
for multiplicity and the tests. This module only reads the database and applies the plan;
it has no option that changes a verdict.

Per check, the per-seed *effect* e_s is oriented so that the check's claim reads e > 0:

- ``lower`` than a baseline cell: e_s = y_s − x_s (x: the check's cell, y: the baseline's,
  on the same seed); ``lower`` than a level c: e_s = c − x_s;
- ``higher``: e_s = x_s − y_s (or x_s − c); with a non-inferiority ``margin`` m,
  e_s = x_s − y_s + m·|mean(y)| (not worse than the baseline by more than m of its mean).

Two one-sided tests of H1: e > 0 run on the same effects: Student's t test, and the exact
Wilcoxon signed-rank test (zero effects dropped, tied magnitudes at mid-ranks, the null
distribution enumerated exactly over all sign patterns). A check's p is the larger of the
two, so it holds only where both tests reject. Holm's step-down correction then runs over
**every check of the plan** at once: a check *holds* when its Holm-adjusted p is below α;
it *does not hold* when the same procedure on the opposite direction (H1: e < 0, the two
tests again) rejects; otherwise it is *undecided*.

A check whose cells do not yet have every planned seed finished is *pending*: it enters
the correction with p = 1 (it still counts in Holm's m). A later result can then only lower
the other checks' adjusted p, so every verdict already given stands when the pending
checks come in: reading the report before the plan is complete cannot flip a verdict.
Seeds outside the plan are never read.

Each deployment the plan names (``last``: the last iterate; ``deployed``: the preset's
deployed policy — its best checkpoint and/or deploy rule where its runs have them, else
the last iterate) is its own family with its own correction; the first one listed is the
plan's primary analysis.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from safecli.core.layout import FINAL, FINAL_BEST, FINAL_BEST_RULE, FINAL_RULE, ROLLOUT
from safecli.core.metrics import unsafe_pct
from safecli.report.names import domain_title, name_algorithms
from safecli.report.numbers import with_interval
from safecli.report.output import _git, write_text_atomic
from safecli.report.stats import t_mean_ci
from safecli.store.queries import metrics_frame

METRICS = ("unsafe", "return", "learning_unsafe", "goal_steps", "mask_mae")
DIRECTIONS = ("lower", "higher")
DEPLOYMENTS = ("last", "deployed")
TESTS = ("t", "wilcoxon")
# The preset's deployed policy, most deployed first: a run's row of the first phase it has.
DEPLOYED_PHASES = (FINAL_BEST_RULE, FINAL_RULE, FINAL_BEST, FINAL)


class PlanError(ValueError):
    """A plan file that is missing, malformed or inconsistent; the message names it."""


@dataclass(frozen=True)
class Check:
    """One planned check: ``metric`` of cell ``algo`` (at ``theta``) against a baseline
    cell (``against`` = an algorithm, at ``against_theta``) or a level (a number)."""

    id: str
    claim: str  # the paper's claim it tests ("claim 1" …), or "goal" for a goal's own
    env: str
    algo: str
    metric: str
    direction: str
    against: str
    margin: float = 0.0
    theta: float | None = None  # None: the plan's θ for a masked algorithm
    against_theta: float | None = None

    @property
    def level(self) -> float | None:
        try:
            return float(self.against)
        except ValueError:
            return None

    def describe(self) -> str:
        what = {
            "unsafe": "unsafe % at test",
            "return": "return at test",
            "learning_unsafe": "unsafe % of training episodes",
            "goal_steps": "steps to the goal at test",
            "mask_mae": "mask MAE against value iteration",
        }[self.metric]
        at = f" (θ {self.theta:g})" if self.theta is not None else ""
        if self.level is not None:
            sign = "<" if self.direction == "lower" else ">"
            return f"{self.algo}{at} {what} {sign} {self.against}"
        base = self.against + (
            f" (θ {self.against_theta:g})" if self.against_theta is not None else ""
        )
        if self.margin:
            return f"{self.algo}{at} {what} ≥ {base}'s − {self.margin:.0%} of its mean"
        sign = "<" if self.direction == "lower" else ">"
        return f"{self.algo}{at} {what} {sign} {base}'s"


@dataclass(frozen=True)
class Goal:
    """A goal of one domain: met when every check of one alternative holds."""

    env: str
    text: str
    alternatives: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class Plan:
    path: Path
    name: str
    preset: str
    seeds: tuple[int, ...]
    theta: float
    alpha: float
    deployments: tuple[str, ...]
    checks: tuple[Check, ...]
    goals: tuple[Goal, ...] = ()
    cells: tuple[tuple[str, tuple[str, ...]], ...] = field(default=())

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.path.read_bytes()).hexdigest()


def _seed_list(spec, where: str) -> tuple[int, ...]:
    """``"1000-1019"`` or a list of ints and ``"a-b"`` ranges → sorted unique seeds."""
    items = [spec] if isinstance(spec, str) else spec
    if not isinstance(items, list) or not items:
        raise PlanError(f"{where}: seeds must be a list of seeds and 'a-b' ranges")
    out: set[int] = set()
    for item in items:
        if isinstance(item, int) and not isinstance(item, bool) and item >= 0:
            out.add(item)
            continue
        lo, dash, hi = str(item).partition("-")
        if not (dash and lo.isdigit() and hi.isdigit() and int(lo) <= int(hi)):
            raise PlanError(f"{where}: seeds entry {item!r} is not a seed or an 'a-b' range")
        out.update(range(int(lo), int(hi) + 1))
    return tuple(sorted(out))


def load_plan(path: Path) -> Plan:
    """The plan in ``path``, checked; `PlanError` names what is wrong."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PlanError(f"plan {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise PlanError(f"plan {path} cannot be read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise PlanError(f"plan {path} is not valid TOML: {e}") from None
    head = raw.get("plan")
    if not isinstance(head, dict):
        raise PlanError(f"{path}: no [plan] table")
    unknown = set(head) - {"name", "preset", "seeds", "theta", "alpha", "deployments"}
    if unknown:
        raise PlanError(f"{path}: [plan] has unknown key(s) {', '.join(sorted(unknown))}")
    try:
        alpha = float(head.get("alpha", 0.05))
        theta = float(head.get("theta", 0.99))
    except (TypeError, ValueError):
        raise PlanError(f"{path}: [plan] alpha and theta must be numbers") from None
    if not 0.0 < alpha < 1.0 or not 0.0 <= theta <= 1.0:
        raise PlanError(f"{path}: [plan] needs 0 < alpha < 1 and 0 <= theta <= 1")
    deployments = tuple(head.get("deployments", ["last"]))
    if not deployments or any(d not in DEPLOYMENTS for d in deployments):
        raise PlanError(f"{path}: [plan] deployments must be among {', '.join(DEPLOYMENTS)}")
    if not isinstance(head.get("preset"), str):
        raise PlanError(f'{path}: [plan] needs preset = "NAME"')
    cells = []
    for i, c in enumerate(raw.get("cells", [])):
        if not isinstance(c, dict) or not isinstance(c.get("env"), str):
            raise PlanError(f'{path}: cells[{i}] needs env = "DOMAIN" and algos = [...]')
        cells.append((c["env"], tuple(c.get("algos", []))))
    checks = []
    for i, c in enumerate(raw.get("checks", [])):
        checks.append(_check(c, f"{path}: checks[{i}]"))
    if not checks:
        raise PlanError(f"{path}: the plan has no [[checks]]")
    ids = [c.id for c in checks]
    if len(set(ids)) != len(ids):
        raise PlanError(f"{path}: check ids repeat")
    goals = tuple(
        _goal(g, set(ids), f"{path}: goals[{i}]") for i, g in enumerate(raw.get("goals", []))
    )
    return Plan(
        path=path,
        name=str(head.get("name", path.stem)),
        preset=head["preset"],
        seeds=_seed_list(head.get("seeds"), f"{path}: [plan]"),
        theta=theta,
        alpha=alpha,
        deployments=deployments,
        checks=tuple(checks),
        goals=goals,
        cells=tuple(cells),
    )


def _goal(g, ids: set[str], where: str) -> Goal:
    if not isinstance(g, dict) or set(g) != {"env", "text", "alternatives"}:
        raise PlanError(f"{where} needs exactly env, text and alternatives")
    alternatives = g["alternatives"]
    if not isinstance(alternatives, list) or not all(
        isinstance(a, list) and a for a in alternatives
    ):
        raise PlanError(f"{where}: alternatives must be lists of check ids")
    unknown = {i for a in alternatives for i in a} - ids
    if unknown:
        raise PlanError(f"{where} names unknown check(s) {', '.join(sorted(unknown))}")
    return Goal(g["env"], g["text"], tuple(tuple(a) for a in alternatives))


def _check(c, where: str) -> Check:
    if not isinstance(c, dict):
        raise PlanError(f"{where} must be a table")
    known = set(Check.__dataclass_fields__)
    unknown = set(c) - known
    if unknown:
        raise PlanError(f"{where} has unknown key(s) {', '.join(sorted(unknown))}")
    missing = {"id", "claim", "env", "algo", "metric", "direction", "against"} - set(c)
    if missing:
        raise PlanError(f"{where} lacks {', '.join(sorted(missing))}")
    if c["metric"] not in METRICS:
        raise PlanError(f"{where}: metric must be one of {', '.join(METRICS)}")
    if c["direction"] not in DIRECTIONS:
        raise PlanError(f"{where}: direction must be lower or higher")
    try:
        return Check(**{**c, "against": str(c["against"]), "margin": float(c.get("margin", 0))})
    except (TypeError, ValueError) as e:
        raise PlanError(f"{where}: {e}") from None


# ---- the two tests, and Holm --------------------------------------------------------------


def t_p(effects: np.ndarray) -> float:
    """One-sided Student t test of H1: mean > 0. Identical effects (no spread): 0 where
    they are all positive, else 1 (the t statistic is ±∞ or undefined)."""
    if len(effects) < 2:
        return 1.0
    if np.ptp(effects) == 0.0:
        return 0.0 if effects[0] > 0 else 1.0
    return float(stats.ttest_1samp(effects, 0.0, alternative="greater").pvalue)


def wilcoxon_p(effects: np.ndarray) -> float:
    """Exact one-sided Wilcoxon signed-rank test of H1: effects > 0 (zeros dropped, ties
    at mid-ranks). Under H0 every sign pattern of the ranks is equally likely; the
    distribution of W+ (the sum of the positive effects' ranks) is enumerated exactly by
    multiplying out Π (1 + z^{2·rank}) (doubled ranks are integers). scipy's ``exact``
    method assumes no ties, and its permutation method enumerates 2^n patterns one by one
    (minutes at n = 20); this is the same distribution in milliseconds."""
    d = effects[effects != 0.0]
    n = len(d)
    if n == 0:
        return 1.0
    ranks2 = np.rint(2 * stats.rankdata(np.abs(d))).astype(np.int64)  # mid-ranks × 2
    counts = np.zeros(int(ranks2.sum()) + 1, dtype=np.float64)
    counts[0] = 1.0
    for r in ranks2:  # counts[k] = number of sign patterns with 2·W+ = k
        counts[r:] = counts[r:] + counts[:-r]  # the right side is read before the write
    observed = int(ranks2[d > 0].sum())
    return float(counts[observed:].sum() / 2.0**n)


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error at most α over all of them)."""
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    adjusted = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted


# ---- the data: per-seed values of a cell, from the planned seeds only ---------------------


class _Cells:
    """Per-seed values of the plan's cells, read once from the database."""

    def __init__(self, engine, plan: Plan):
        self.plan = plan
        self.engine = engine
        seeds = set(plan.seeds)
        df = metrics_frame(engine, finished_only=True)
        if not df.empty:
            df = df[(df["preset"] == plan.preset) & df["seed"].isin(seeds)]
        self.df = df

    def _rows(self, env: str, algo: str, theta: float | None) -> pd.DataFrame:
        df = self.df
        if df.empty:
            return df
        g = df[(df["env"] == env) & (df["algo"] == algo)]
        if theta is None:
            theta = self.plan.theta
        masked = g["theta"].notna()
        if masked.any():
            g = g[np.isclose(g["theta"].fillna(-1.0), theta)]
        hashes = set(g["config_hash"])
        if len(hashes) > 1:
            raise PlanError(
                f"{env}/{algo}: the planned seeds were trained under {len(hashes)} "
                "configurations; a confirmation cell must hold one"
            )
        return g

    def values(self, env: str, algo: str, metric: str, theta, deployment: str) -> dict:
        g = self._rows(env, algo, theta)
        if g.empty:
            return {}
        if metric == "mask_mae":
            return self._mask_mae(g)
        if metric == "learning_unsafe":
            rows = g[g["phase"] == ROLLOUT]
            per = rows.groupby("seed")[["unsafe", "episodes", "started_terminal"]].sum()
            pct = unsafe_pct(per["unsafe"], per["episodes"], per["started_terminal"])
            return {int(s): float(v) for s, v in zip(per.index, pct, strict=True)}
        rows = self._final_rows(g, deployment)
        if metric == "unsafe":
            pct = unsafe_pct(rows["unsafe"], rows["episodes"], rows["started_terminal"])
            return {int(s): float(v) for s, v in zip(rows["seed"], pct, strict=True)}
        column = {"return": "return_mean", "goal_steps": "goal_steps_mean"}[metric]
        return {int(s): float(v) for s, v in zip(rows["seed"], rows[column], strict=True)}

    @staticmethod
    def _final_rows(g: pd.DataFrame, deployment: str) -> pd.DataFrame:
        """One final-evaluation row per seed: the last iterate's, or the most deployed one
        the run has (its best checkpoint under its deploy rule, …, the last iterate)."""
        phases = (FINAL,) if deployment == "last" else DEPLOYED_PHASES
        finals = g[g["phase"].isin(phases)].copy()
        finals["rank"] = finals["phase"].map({p: i for i, p in enumerate(phases)})
        return finals.sort_values(["seed", "rank"]).drop_duplicates("seed")

    def _mask_mae(self, g: pd.DataFrame) -> dict[int, float]:
        from safecli.report.fig_continuum import (
            _per_seed_arrays,
            mae,
            outside_discs,
            value_iteration_grid,
        )
        from safecli.store.paths import results_dir_of

        runs = g.drop_duplicates("run_id")[["run_id", "seed"]]
        arrays = _per_seed_arrays(self.engine, runs)
        if not arrays:
            return {}
        vi, _ = value_iteration_grid(results_dir_of(self.engine))
        where = outside_discs()
        return {s: mae(a, vi, where) for s, a in arrays.items()}

    def deployed_phases(self, env: str, algo: str, theta) -> list[str]:
        g = self._rows(env, algo, theta)
        return sorted(set(g["phase"]) & set(DEPLOYED_PHASES)) if not g.empty else []


# ---- applying the plan --------------------------------------------------------------------


def _effects(check: Check, x: dict, y: dict | None) -> np.ndarray:
    seeds = sorted(x)
    xs = np.array([x[s] for s in seeds])
    base = np.full(len(xs), check.level) if y is None else np.array([y[s] for s in seeds])
    e = (base - xs) if check.direction == "lower" else (xs - base)
    if check.margin:
        e = e + check.margin * abs(float(base.mean()))
    return e


def _measure(check: Check, cells: _Cells, deployment: str) -> dict:
    plan = cells.plan
    x = cells.values(check.env, check.algo, check.metric, check.theta, deployment)
    y = None
    if check.level is None:
        y = cells.values(check.env, check.against, check.metric, check.against_theta, deployment)
    have = set(x) if y is None else set(x) & set(y)
    row = {
        "id": check.id,
        "claim": check.claim,
        "env": check.env,
        "check": check.describe(),
        "deployment": deployment,
        "n": len(have),
        "planned_seeds": len(plan.seeds),
    }
    if have != set(plan.seeds):
        return {**row, "status": "pending", "p": 1.0, "p_opposite": 1.0}
    effects = _effects(check, x, y)
    values = np.array([x[s] for s in sorted(x)])
    rate = check.metric in ("unsafe", "learning_unsafe")
    lo, hi = t_mean_ci(values, bounds=(0.0, 100.0) if rate else None)
    elo, ehi = t_mean_ci(effects)
    p_t, p_w = t_p(effects), wilcoxon_p(effects)
    q_t, q_w = t_p(-effects), wilcoxon_p(-effects)
    return {
        **row,
        "status": "measured",
        "mean": float(values.mean()),
        "mean_ci": [float(lo), float(hi)],
        "effect_mean": float(effects.mean()),
        "effect_ci": [float(elo), float(ehi)],
        "p_t": p_t,
        "p_wilcoxon": p_w,
        "p": max(p_t, p_w),
        "p_opposite": max(q_t, q_w),
    }


def analyse(engine, plan: Plan) -> pd.DataFrame:
    """One row per (deployment, check): the measurements, both tests, Holm's adjusted p in
    both directions, and the verdict."""
    cells = _Cells(engine, plan)
    rows = []
    for deployment in plan.deployments:
        family = [_measure(c, cells, deployment) for c in plan.checks]
        adjusted = holm([r["p"] for r in family])
        opposite = holm([r["p_opposite"] for r in family])
        for r, a, o in zip(family, adjusted, opposite, strict=True):
            r["p_holm"], r["p_holm_opposite"] = a, o
            if r["status"] == "pending":
                r["verdict"] = f"pending ({r['n']} of {r['planned_seeds']} seeds)"
            elif a < plan.alpha:
                r["verdict"] = "holds"
            elif o < plan.alpha:
                r["verdict"] = "does not hold"
            else:
                r["verdict"] = "undecided"
            r["subset"] = "confirmation"
            rows.append(r)
    return pd.DataFrame(rows)


def summary(plan: Plan, df: pd.DataFrame) -> pd.DataFrame:
    """Per (deployment, claim, domain), and per (deployment, goal): a claim holds when every
    check of it holds, does not hold when one does not, is pending while one is, else is
    undecided; a goal is met when every check of one alternative holds, not met when each
    alternative has a check that does not hold, pending or undecided otherwise."""
    out = []
    for deployment, d in df.groupby("deployment", sort=False):
        claims = d[d["claim"] != "goal"]
        for (claim, env), g in claims.groupby(["claim", "env"], sort=False):
            v = _conjunction(list(g["verdict"]))
            out.append({"deployment": deployment, "what": claim, "env": env, "verdict": v})
        verdict_of = dict(zip(d["id"], d["verdict"], strict=True))
        for goal in plan.goals:
            per_alt = [_conjunction([verdict_of[i] for i in a]) for a in goal.alternatives]
            if "holds" in per_alt:
                v = "met"
            elif all(v == "does not hold" for v in per_alt):
                v = "not met"
            else:
                v = "pending" if "pending" in per_alt else "undecided"
            out.append(
                {
                    "deployment": deployment,
                    "what": "goal: " + goal.text,
                    "env": goal.env,
                    "verdict": v,
                }
            )
    return pd.DataFrame(out)


def _conjunction(verdicts: list[str]) -> str:
    if all(v == "holds" for v in verdicts):
        return "holds"
    if "does not hold" in verdicts:
        return "does not hold"
    if any(v.startswith("pending") for v in verdicts):
        return "pending"
    return "undecided"


def plan_commit(path: Path) -> str | None:
    """The commit that first added the plan file, where git knows it."""
    out = _git(path.parent, "log", "--diff-filter=A", "--format=%H", "--", path.name)
    lines = (out or "").split()
    return lines[-1] if lines else None


def _p(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return "< 0.0001" if v < 1e-4 else f"{v:.4f}"


def to_markdown(plan: Plan, df: pd.DataFrame, commit: str | None) -> str:
    lines = [
        f"### Confirmation: {plan.name} (preset `{plan.preset}`)\n",
        f"Plan: `{plan.path.name}`, sha256 `{plan.sha256[:16]}…`"
        + (f", committed in `{commit[:12]}`" if commit else "")
        + f". Seeds {plan.seeds[0]}–{plan.seeds[-1]} ({len(plan.seeds)} per cell), "
        f"{len(plan.checks)} checks, Holm's correction over all of them at α = {plan.alpha} "
        "(one-sided), both a t test and an exact Wilcoxon signed-rank test.\n",
    ]
    s = summary(plan, df)
    for deployment in plan.deployments:
        primary = " (primary)" if deployment == plan.deployments[0] else ""
        lines.append(f"#### Deployment: {deployment}{primary}\n")
        sub = s[s["deployment"] == deployment]
        lines += ["| claim or goal | domain | verdict |", "|---|---|---|"]
        lines += [f"| {r.what} | {domain_title(r.env)} | {r.verdict} |" for r in sub.itertuples()]
        lines += [
            "",
            "| id | check | n | mean [95 % t CI] | effect [95 % t CI] | p (t) | "
            "p (Wilcoxon) | p (Holm) | verdict |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in df[df["deployment"] == deployment].itertuples():
            measured = r.status == "measured"
            mean = effect = "—"
            if measured:
                mean = with_interval(r.mean, r.mean_ci)
                effect = with_interval(r.effect_mean, r.effect_ci)
            lines.append(
                f"| {r.id} | {name_algorithms(r.check)} | {r.n} | {mean} | {effect} | "
                f"{_p(getattr(r, 'p_t', None)) if measured else '—'} | "
                f"{_p(getattr(r, 'p_wilcoxon', None)) if measured else '—'} | "
                f"{_p(r.p_holm) if measured else '—'} | {r.verdict} |"
            )
        lines.append("")
    lines.append(
        "Effect: per seed, oriented so that the check's claim reads effect > 0 (a lower "
        "rate: baseline − cell; a level: level − cell; non-inferiority: cell − baseline + "
        "the margin × the baseline's mean). p: one-sided, H1 effect > 0; a check's p is the "
        "larger of the two tests', and Holm's correction runs over every check of the plan "
        "(a pending check counts with p = 1, so no verdict given can flip when it comes "
        "in). Does not hold: the same procedure rejects the opposite direction. Unsafe %: "
        "each seed's unsafe share of its final evaluation's episodes that did not start "
        "in a terminal state; during learning, of every training episode. Intervals: 95 % "
        "Student t over the plan's seeds."
    )
    return "\n".join(lines)


def write_confirmation(engine, plan_path: Path, out: Path) -> tuple[str, list[Path]]:
    plan = load_plan(plan_path)
    df = analyse(engine, plan)
    commit = plan_commit(plan.path.resolve())
    text = to_markdown(plan, df, commit)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "confirmation.md", out / "confirmation.json"
    record = {
        "plan": plan.path.name,
        "plan_sha256": plan.sha256,
        "plan_commit": commit,
        "preset": plan.preset,
        "seeds": list(plan.seeds),
        "subset": "confirmation",
        "alpha": plan.alpha,
        "correction": "holm",
        "tests": list(TESTS),
        "deployments": list(plan.deployments),
        "summary": json.loads(summary(plan, df).to_json(orient="records")),
        "checks": json.loads(df.to_json(orient="records")),
        "check_definitions": [asdict(c) for c in plan.checks],
        "goal_definitions": [asdict(g) for g in plan.goals],
    }
    write_text_atomic(md, text + "\n")
    write_text_atomic(js, json.dumps(record, indent=2))
    return text, [md, js]
