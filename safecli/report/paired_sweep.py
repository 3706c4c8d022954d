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
from safecli.report.paired import paired_comparison
from safecli.report.stats import t_mean_ci
from safecli.report.unsafe_rates import seed_unsafe_rates
from safecli.store.queries import metrics_frame, runs_frame


def knob_default(param: str) -> str | None:
    """The knob's default: a stored configuration leaves out algorithm knobs at theirs."""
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
    if value is None and cfg.get("algo_settings"):
        value = knob_default(param)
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


def _ci(values, bounds: tuple[float, float] | None = None) -> str:
    """The mean with its 95 % t interval (a rate's clipped to ``bounds``, as elsewhere)."""
    values = np.asarray(values, dtype=float)
    lo, hi = t_mean_ci(values, bounds=bounds)
    inner = "" if np.isnan(lo) else f" [{lo:.3g}, {hi:.3g}]"
    return f"{values.mean():.3g}{inner}"


def table(df: pd.DataFrame, baseline: str) -> str:
    lines = []
    for algo, g in df.groupby("algo", sort=False):
        base = g[g["value"] == baseline].set_index("seed")
        lines += [
            f"\n#### {label(algo)}\n",
            "| value | seeds | unsafe % per seed | unsafe % | return | learning unsafe % "
            "| Δ unsafe pp [95 % t] | p (safer) | Δ return [95 % t] | Δ learning unsafe pp |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for value, v in g.groupby("value", sort=False):
            v = v.set_index("seed")
            per = " ".join(f"{x:.2f}" for x in v["unsafe_pct"])
            row = [value, ",".join(map(str, v.index)), per, _ci(v["unsafe_pct"], RATE)]
            row += [_ci(v["return_mean"]), _ci(v["learning_unsafe_pct"], RATE)]
            if value == baseline or base.empty:
                row += ["—"] * 4
            else:
                du = paired_comparison(
                    v["unsafe_pct"].to_dict(), base["unsafe_pct"].to_dict(), higher_is_better=False
                )
                dr = paired_comparison(v["return_mean"].to_dict(), base["return_mean"].to_dict())
                dl = paired_comparison(
                    v["learning_unsafe_pct"].to_dict(), base["learning_unsafe_pct"].to_dict()
                )
                p_safer = "—" if du.p_better is None else f"{du.p_better:.3g}"  # too few seeds
                row += [_fmt(du), p_safer, _fmt(dr), _fmt(dl)]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _fmt(p) -> str:
    if p.diff_ci is None:
        return f"{p.diff_mean:+.3g}"
    return f"{p.diff_mean:+.3g} [{p.diff_ci[0]:+.3g}, {p.diff_ci[1]:+.3g}]"


def paired_report(engine, env: str, param: str, baseline: str, **selection) -> str:
    """The Markdown tables of `per_seed`'s swept algorithms (``selection``: its ``phase``,
    ``where`` and ``algos``); `NoSweep` if there is none."""
    baseline = baseline.lower()
    df = per_seed(engine, env, param, baseline, **selection)
    df = df[df.groupby("algo")["value"].transform("nunique") > 1]  # swept algorithms only
    phase = selection.get("phase", "final")
    if df.empty:
        raise NoSweep(f"no finished sweep of {param} on {env} with phase {phase}")
    return f"### {domain_title(env)}: {param} (baseline {baseline}), phase {phase}\n" + table(
        df, baseline
    )
