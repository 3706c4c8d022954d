"""``safecli report paired``: one switch measured alone — each value of a swept knob
against its baseline value, paired by seed, per algorithm (what ``safecli sweep ENV
--param KNOB --values …`` trained).

Runs are told apart by the knob's value in their stored configuration (``config_json``:
the algorithm's settings, else the training settings), so one database can hold several
sweeps of one domain. Per (algorithm, value): the seeds, the final evaluation's unsafe %
(of episodes not started in a terminal region; ``--deploy`` picks which final
evaluation) and return, the unsafe % of every real training episode (phase ``rollout``,
Two-DQN's stage 1 included), each as a mean over seeds with a 95 % Student-t interval;
then the paired difference value − baseline on the shared seeds (mean, 95 % t interval,
one-sided paired t test that the value is safer) — `safecli.report.paired`.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd

from safecli.config import AlgoSettings, TrainSettings
from safecli.report.names import domain_title, label
from safecli.report.numbers import with_interval
from safecli.report.paired import paired_comparison
from safecli.report.stats import MEAN_CI_LABEL, mean_ci
from safecli.report.unsafe_rates import seed_unsafe_rates
from safecli.store.queries import metrics_frame, runs_frame


def knob_default(param: str) -> str | None:
    """The knob's default: a stored configuration leaves out algorithm knobs at theirs, and
    training settings added later (``later``) too, so older hashes stay as they were."""
    for cls in (AlgoSettings, TrainSettings):
        for f in dataclasses.fields(cls):
            if f.name == param and f.default is not dataclasses.MISSING:
                return str(f.default).lower()
    return None


def knob_value(config_json: str, param: str) -> tuple[str | None, str]:
    """The knob's value in a stored configuration, and the rest of that configuration."""
    cfg = json.loads(config_json)
    value = None
    for part in (cfg.get("algo_settings", {}), cfg.get("train", {})):
        if param in part:
            value = str(part.pop(param)).lower()
    if value is None:  # left out at its default (a knob the algorithm does not read: all
        value = knob_default(param)  # its runs share the value, so it is no sweep)
    return value, json.dumps(cfg, sort_keys=True)


class AmbiguousSweep(ValueError):
    """More than one sweep of the knob fits equally well: the caller must pick one."""


class NoSweep(ValueError):
    """No finished sweep of the knob with that baseline and final evaluation."""


def differing_knobs(rests: list[str]) -> list[str]:
    """The settings (``section.knob``) whose values differ between stored configurations."""
    parsed = [json.loads(r) for r in rests]
    names = set()
    for section in ("algo_settings", "train"):
        parts = [cfg.get(section, {}) for cfg in parsed]
        for knob in set().union(*parts):
            if len({json.dumps(p.get(knob), sort_keys=True) for p in parts}) > 1:
                names.add(knob)
    return sorted(names) or ["settings outside algo_settings and train"]


PRESET = "preset"  # the `param` that pairs presets rather than one knob's values


def per_seed(
    engine,
    env: str,
    param: str,
    baseline: str,
    phase: str = "final",
    where: dict | None = None,
    algos: list[str] | None = None,
) -> pd.DataFrame:
    """Per seed of each run that differs from its algorithm's baseline run in ``param``
    alone (so another sweep's runs in the same database are left out). ``where`` (knob →
    value) keeps to runs with those values: which sweep, where two sweep the same knob
    from different settings. ``param="preset"`` pairs whole configurations instead, named
    by the preset they ran under, each algorithm at each θ a cell of its own."""
    m = metrics_frame(engine, envs=[env], finished_only=True)
    runs = runs_frame(engine, with_config=True)
    runs = runs[runs["env"] == env]
    if algos:
        runs = runs[runs["algo"].isin(algos)]
    for knob, wanted in (where or {}).items():
        values = [knob_value(c, knob)[0] for c in runs["config_json"]]
        runs = runs[[v == str(wanted).lower() for v in values]]
    if param == PRESET:
        pairs = zip(runs["algo"], runs["theta"], strict=True)
        cells = [a if pd.isna(t) else f"{a} θ={t:g}" for a, t in pairs]
        runs = runs.assign(algo=cells, value=runs["preset"].str.lower(), rest="")
    else:
        parsed = [knob_value(c, param) for c in runs["config_json"]]
        runs = runs.assign(value=[v for v, _ in parsed], rest=[r for _, r in parsed])
    # The sweep, per algorithm: the rest-of-configuration that holds the baseline value and
    # the most other values of the knob (runs of another sweep differ in their rest).
    spread = runs.groupby(["algo", "rest"])["value"].agg(
        has_base=lambda v: baseline in set(v), values="nunique"
    )
    spread = spread[spread["has_base"]].reset_index().sort_values("values")
    for algo, g in spread.groupby("algo"):
        # two sweeps of this knob from different settings, as large: say what tells them apart
        most = g["values"].max()
        tied = g[g["values"] == most]
        if len(tied) > 1 and most > 1:
            raise AmbiguousSweep(
                f"{algo}: {len(tied)} sweeps of {param} on {env} with {most} values "
                f"each; pick one with --where KNOB=VALUE (they differ in: "
                f"{', '.join(differing_knobs(list(tied['rest'])))})"
            )
    sweep_rest = spread.groupby("algo")["rest"].last()
    runs = runs[runs["rest"] == runs["algo"].map(sweep_rest)]
    m = m.drop(columns="algo").merge(runs[["run_id", "algo", "value"]], on="run_id")
    rows = []
    for (algo, value), g in m.groupby(["algo", "value"], sort=False):
        final = g[g["phase"] == phase]
        if final.empty:
            continue
        unsafe = seed_unsafe_rates(final)
        learning = seed_unsafe_rates(g[g["phase"] == "rollout"])
        returns = final.set_index("seed")["return_mean"]
        rows += [
            dict(algo=algo, value=value, seed=seed, unsafe_pct=rate,
                 return_mean=float(returns[seed]), learning_unsafe_pct=learning.get(seed))
            for seed, rate in sorted(unsafe.items())
        ]  # fmt: skip
    columns = ["algo", "value", "seed", "unsafe_pct", "return_mean", "learning_unsafe_pct"]
    return pd.DataFrame(rows, columns=columns)


RATE = (0.0, 100.0)  # a mean rate lies in [0, 100] %, and so does its interval


def _mean_ci(values, bounds: tuple[float, float] | None = None) -> dict:
    """The mean with its 95 % t interval (a rate's clipped to ``bounds``, as elsewhere);
    no interval below `MIN_SEEDS` seeds."""
    values = np.asarray(values, dtype=float)
    mean = float(values.mean()) if len(values) and not np.isnan(values).any() else None
    return {"mean": mean, "ci": mean_ci(values, bounds)}


def _paired(p) -> dict:
    return {"mean": p.diff_mean, "ci": p.diff_ci, "p_better": p.p_better, "seeds": p.n}


def rows(df: pd.DataFrame, baseline: str) -> list[dict]:
    """Per (algorithm, value): the seeds, each seed's unsafe %, the means over seeds with
    their intervals, and (values other than the baseline) the paired differences."""
    out = []
    for algo, g in df.groupby("algo", sort=False):
        base = g[g["value"] == baseline].set_index("seed")
        for value, v in g.groupby("value", sort=False):
            v = v.set_index("seed")
            row = {
                "algo": algo,
                "value": value,
                "baseline": value == baseline,
                "seeds": [int(s) for s in v.index],
                "unsafe_pct_per_seed": [float(x) for x in v["unsafe_pct"]],
                "unsafe_pct": _mean_ci(v["unsafe_pct"], RATE),
                "return_mean": _mean_ci(v["return_mean"]),
                "learning_unsafe_pct": _mean_ci(v["learning_unsafe_pct"], RATE),
                "vs_baseline": None,
            }
            if value != baseline and not base.empty:
                row["vs_baseline"] = {
                    "unsafe_pp": _paired(paired_comparison(
                        v["unsafe_pct"].to_dict(), base["unsafe_pct"].to_dict(),
                        higher_is_better=False,
                    )),
                    "return": _paired(paired_comparison(
                        v["return_mean"].to_dict(), base["return_mean"].to_dict()
                    )),
                    "learning_unsafe_pp": _paired(paired_comparison(
                        v["learning_unsafe_pct"].to_dict(),
                        base["learning_unsafe_pct"].to_dict(),
                        higher_is_better=False,
                    )),
                }  # fmt: skip
            out.append(row)
    return out


def _ci(cell: dict) -> str:
    return with_interval(cell["mean"], cell["ci"])


def _fmt(d: dict) -> str:
    return with_interval(d["mean"], d["ci"], signed=True)  # None: no seed in common


def table(table_rows: list[dict]) -> str:
    lines = []
    for algo in dict.fromkeys(r["algo"] for r in table_rows):
        lines += [
            f"\n#### {label(algo)}\n",
            "| value | seeds | unsafe % per seed | unsafe % | return | learning unsafe % "
            "| Δ unsafe pp [95 % t] | p (safer) | Δ return [95 % t] | Δ learning unsafe pp |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in (r for r in table_rows if r["algo"] == algo):
            per = " ".join(f"{x:.2f}" for x in r["unsafe_pct_per_seed"])
            row = [r["value"], ",".join(map(str, r["seeds"])), per, _ci(r["unsafe_pct"])]
            row += [_ci(r["return_mean"]), _ci(r["learning_unsafe_pct"])]
            d = r["vs_baseline"]
            if d is None:
                row += ["—"] * 4
            else:
                p = d["unsafe_pp"]["p_better"]
                p_safer = "—" if p is None else f"{p:.3g}"  # too few seeds
                row += [_fmt(d["unsafe_pp"]), p_safer, _fmt(d["return"])]
                row.append(_fmt(d["learning_unsafe_pp"]))
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def paired_report(
    engine, env: str, param: str, baseline: str, as_json: bool = False, **selection
) -> str:
    """The Markdown tables (or JSON) of `per_seed`'s swept algorithms (``selection``: its
    ``phase``, ``where`` and ``algos``); `NoSweep` if there is none."""
    baseline = baseline.lower()
    df = per_seed(engine, env, param, baseline, **selection)
    df = df[df.groupby("algo")["value"].transform("nunique") > 1]  # swept algorithms only
    phase = selection.get("phase", "final")
    if df.empty:
        raise NoSweep(f"no finished sweep of {param} on {env} with phase {phase}")
    found = rows(df, baseline)
    if as_json:
        payload = {
            "report": "paired",
            "env": env,
            "param": param,
            "baseline": baseline,
            "phase": phase,
            "where": selection.get("where") or {},
            "interval": MEAN_CI_LABEL,
            "difference": "value minus baseline on the seeds both have; 95 % paired t "
            "interval; p_better: one-sided paired t test that the value is better "
            "(safer, or a higher return)",
            "rows": found,
        }
        return json.dumps(payload, indent=2, allow_nan=False)
    return f"### {domain_title(env)}: {param} (baseline {baseline}), phase {phase}\n" + table(found)
