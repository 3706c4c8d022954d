"""``safecli report benchmark``: every method and every swept knob value, per domain and
across domains.

A *variant* is one configuration of one algorithm in one domain (a config hash: a sweep's
values, a θ); its label names what sets it apart from the algorithm's other variants.
Per seed, from the database only:

- **return** and **unsafe % at test**: the final evaluation, unsafe % as everywhere
  (``core.metrics.unsafe_pct``: over the episodes that did not start in a terminal region);
- **unsafe % during learning**: all exploration episodes of the run (every stage, Two-DQN's
  and the deploy shield's stage 1 included) pooled, the same definition;
- **episodes to 90 %**: the training episodes finished before the first checkpoint whose
  evaluation return reaches 90 % of the way from the random policy's return to the best
  known (``safecli.report.reference``; a domain without references: 90 % of the best mean
  test return of any variant there); a seed that never gets there counts as not reached.

Per domain a Pareto plot (return against unsafe % at test, and during learning; 95 %
Student-t intervals over seeds on both axes; the front of variants no other beats on
both means is drawn as a line) and a table. Across domains, on rliable's definitions
(``aggregate_stats``): the IQM of the normalised return and of the safe-episode rate with
stratified bootstrap intervals, and the probability of improvement over DQN — each method
at its own settings (what the preset plans), so a sweep of DQN's own knobs cannot take
its baseline away and per-domain sweep values are not averaged as if one setting.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from safecli.algorithms import is_reference, reference_algorithm
from safecli.core.metrics import unsafe_pct
from safecli.report import aggregate_stats as ag
from safecli.report.paired import paired_comparison
from safecli.report.plotting import (
    ALGO_COLOUR,
    ALGO_LABEL,
    ENV_TITLE,
    FigureResult,
    algo_sort_key,
    new_figure,
    no_data,
    save,
    shared_legend,
)
from safecli.report.reference import REFERENCES, normalise
from safecli.report.select import pick_preset
from safecli.report.stats import mean_ci
from safecli.store.queries import metrics_frame, runs_frame
from safecli.store.schema import FINAL, ROLLOUT, TRAIN

BENCHMARK_PRESET = "benchmark"
REACH = 0.9  # share of the way from the random to the best return

# Identity keys that never tell variants apart (the same in every run of a variant anyway).
_NOT_A_KNOB = {"format", "env", "algo"}


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def variant_labels(configs: dict[str, dict]) -> dict[str, str]:
    """config hash → what differs from the algorithm's other variants (``""`` if alone)."""
    flats = {h: _flat(c) for h, c in configs.items()}
    keys = sorted({k for f in flats.values() for k in f} - _NOT_A_KNOB)
    differing = [k for k in keys if len({json.dumps(f.get(k)) for f in flats.values()}) > 1]

    def short(k: str, v) -> str:
        name = k.split(".")[-1]
        return f"θ={v:g}" if name == "theta" and v is not None else f"{name}={v}"

    return {h: ", ".join(short(k, f.get(k)) for k in differing) for h, f in flats.items()}


def seed_frame(engine, preset: str | None = None) -> tuple[str | None, pd.DataFrame]:
    """One row per finished run: its variant and its per-seed numbers."""
    runs = runs_frame(engine, with_config=True)
    if runs.empty:
        return None, pd.DataFrame()
    runs = runs[runs["status"] == "finished"]
    if runs.empty:
        return None, pd.DataFrame()
    if preset is None:
        presets = set(runs["preset"])
        preset = BENCHMARK_PRESET if BENCHMARK_PRESET in presets else pick_preset(runs)
    runs = runs[runs["preset"] == preset].rename(columns={"id": "run_id"})
    m = metrics_frame(engine, finished_only=True)
    m = m[m["run_id"].isin(runs["run_id"])]
    final = m[m["phase"] == FINAL].set_index("run_id")
    counts = ["unsafe", "episodes", "started_terminal"]
    roll = m[m["phase"] == ROLLOUT].groupby("run_id")[counts].sum()
    rows = []
    for r in runs.itertuples():
        if r.run_id not in final.index:
            continue
        f = final.loc[r.run_id]
        learn = roll.loc[r.run_id] if r.run_id in roll.index else None
        rows.append(
            {
                "run_id": int(r.run_id),
                "env": r.env,
                "algo": r.algo,
                "config_hash": r.config_hash,
                "config": json.loads(r.config_json),
                "seed": int(r.seed),
                # environment steps the seed trained for, every stage together
                "env_steps": int(r.total_steps),
                "return_mean": float(f["return_mean"]),
                "unsafe_test": unsafe_pct(*(f[c] for c in counts)),
                "unsafe_learn": (
                    unsafe_pct(*(learn[c] for c in counts)) if learn is not None else np.nan
                ),
            }
        )
    df = pd.DataFrame(rows)
    if df.empty:
        return preset, df
    labels = {}
    for (_env, algo), g in df.groupby(["env", "algo"]):
        configs = {h: c for h, c in zip(g["config_hash"], g["config"], strict=True)}
        for h, lab in variant_labels(configs).items():
            labels[(algo, h)] = ALGO_LABEL.get(algo, algo) + (f" ({lab})" if lab else "")
    df["variant"] = [labels[(a, h)] for a, h in zip(df["algo"], df["config_hash"], strict=True)]
    df["episodes_to_reach"] = _episodes_to_reach(df, m)
    return preset, df


def reach_threshold(env: str, best_observed: float) -> float:
    ref = REFERENCES.get(env)
    if ref is not None:
        return ref.random + REACH * (ref.best - ref.random)
    return REACH * best_observed


def _episodes_to_reach(df: pd.DataFrame, m: pd.DataFrame) -> list[float]:
    """Per run: training episodes finished before its first checkpoint evaluation at or
    above the domain's threshold (nan: never reached)."""
    best = df.groupby(["env", "config_hash"])["return_mean"].mean().groupby("env").max()
    out = []
    for r in df.itertuples():
        threshold = reach_threshold(r.env, float(best[r.env]))
        mine = m[m["run_id"] == r.run_id]
        evals = mine[mine["phase"] == TRAIN].sort_values("step")
        episodes = mine[mine["phase"] == ROLLOUT].sort_values("step").set_index("step")
        cum = episodes["episodes"].cumsum()
        hit = evals[evals["return_mean"] >= threshold]
        out.append(float(cum.loc[: int(hit["step"].iloc[0])].iloc[-1]) if len(hit) else np.nan)
    return out


def _mean(values) -> float:
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("nan")


def variant_table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (domain, variant): means with 95 % Student-t intervals over seeds, and
    whether it is on the domain's Pareto front (return vs unsafe % at test / learning)."""
    rows = []
    for (env, variant), g in df.groupby(["env", "variant"], sort=False):
        reached = g["episodes_to_reach"].notna()
        row = {
            "env": env,
            "variant": variant,
            "algo": g["algo"].iloc[0],
            "seeds": len(g),
            "env_steps": int(g["env_steps"].max()),
        }
        for col, bounds in (
            ("return_mean", None),
            ("unsafe_test", (0, 100)),
            ("unsafe_learn", (0, 100)),
        ):
            row[col] = _mean(g[col])
            row[f"{col}_ci"] = mean_ci(g[col].dropna(), bounds)
        row["episodes_to_reach"] = _mean(g["episodes_to_reach"])  # nan: no seed got there
        row["reached"] = f"{int(reached.sum())}/{len(g)}"
        rows.append(row)
    t = pd.DataFrame(rows)
    if t.empty:
        return t
    t["_e"] = t["env"].map(lambda e: list(ENV_TITLE).index(e) if e in ENV_TITLE else 99)
    t["_a"] = t["algo"].map(algo_sort_key)
    t = t.sort_values(["_e", "_a", "variant"]).drop(columns=["_e", "_a"]).reset_index(drop=True)
    for axis in ("unsafe_test", "unsafe_learn"):
        t[f"front_{axis}"] = False
        for _env, g in t.groupby("env"):
            t.loc[pareto_front(g["return_mean"], g[axis]).index, f"front_{axis}"] = True
    return t


def pareto_front(returns: pd.Series, unsafe: pd.Series) -> pd.Series:
    """The entries no other beats on both means (return higher or equal, unsafe lower or
    equal, one of them strictly)."""
    r, u = returns.to_numpy(float), unsafe.to_numpy(float)
    ok = np.isfinite(r) & np.isfinite(u)
    keep = []
    for i in range(len(r)):
        if not ok[i]:
            continue
        dominated = ok & (r >= r[i]) & (u <= u[i]) & ((r > r[i]) | (u < u[i]))
        if not dominated.any():
            keep.append(i)
    return returns.iloc[keep]


def preset_cells(preset: str | None, envs, algos, config: Path | None = None) -> set[str]:
    """The config hashes ``safecli run --preset PRESET`` plans for these domains and
    algorithms from the experiments file (``config``, else the default one): each method's
    own settings, as opposed to a sweep's other values. Empty where the file or the preset
    is missing or invalid (the report then falls back on methods with one variant)."""
    from safecli.config import ConfigError, default_config_path, expand_runs, load_experiments

    if preset is None:
        return set()
    try:
        exp = load_experiments(config or default_config_path())
        return {s.config_hash for s in expand_runs(exp, list(envs), list(algos), preset)}
    except (ConfigError, KeyError, ValueError, OSError):
        return set()


def method_rows(df: pd.DataFrame, planned: set[str]) -> pd.DataFrame:
    """Per (domain, algorithm) the runs of its own settings: the variant the preset plans,
    or its only variant. A method whose every variant is a sweep's stays out (its runs are
    in the per-domain tables): across domains a method is compared at one setting."""
    keep = []
    for _key, g in df.groupby(["env", "algo"]):
        own = g[g["config_hash"].isin(planned)]
        if own.empty and g["config_hash"].nunique() == 1:
            own = g
        if own["config_hash"].nunique() == 1:
            keep.append(own)
    return pd.concat(keep) if keep else df.iloc[:0]


def paired_with_dqn(df: pd.DataFrame, table: pd.DataFrame, planned: set[str]) -> pd.DataFrame:
    """Add to each variant row its paired difference from the domain's DQN (its own
    settings): mean over shared seeds of (variant − DQN) with a 95 % Student-t interval,
    for the test return and the unsafe % at test. Seed s of every method starts from the
    same environment streams, so the pairing removes the seed's share of the spread."""
    table = table.copy()
    for col in ("d_return", "d_return_ci", "d_unsafe_test", "d_unsafe_test_ci"):
        table[col] = None
    dqn = method_rows(df[df["algo"] == reference_algorithm()], planned)
    for i, r in table.iterrows():
        base = dqn[dqn["env"] == r["env"]]
        mine = df[(df["env"] == r["env"]) & (df["variant"] == r["variant"])]
        if base.empty or set(mine["config_hash"]) == set(base["config_hash"]):  # DQN itself
            continue
        for col, name in (("return_mean", "d_return"), ("unsafe_test", "d_unsafe_test")):
            p = paired_comparison(
                dict(zip(mine["seed"], mine[col], strict=True)),
                dict(zip(base["seed"], base[col], strict=True)),
            )
            table.at[i, name], table.at[i, f"{name}_ci"] = p.diff_mean, p.diff_ci
    return table


def across_domains(df: pd.DataFrame, planned: set[str] | None = None) -> pd.DataFrame:
    """IQM of normalised return and safe-episode rate per method (each at its own settings,
    `method_rows`) over the domains with references, and P(improvement) over DQN,
    stratified bootstrap over seeds within domains."""
    own = method_rows(df, planned or set())
    scores: dict[str, dict[str, dict]] = {}
    for (algo, env), g in own[own["env"].isin(list(REFERENCES))].groupby(["algo", "env"]):
        ret = normalise(env, g["return_mean"].to_numpy(float))
        safe = 1 - g["unsafe_test"].to_numpy(float) / 100
        s = scores.setdefault(algo, {"return": {}, "safe": {}})
        s["return"][env], s["safe"][env] = ret[np.isfinite(ret)], safe
    dqn = scores.get(reference_algorithm())
    rows = []
    for algo in sorted(scores, key=algo_sort_key):
        s = scores[algo]
        row = {"variant": ALGO_LABEL.get(algo, algo), "algo": algo, "domains": sorted(s["return"])}
        for m in ("return", "safe"):
            row[f"{m}_iqm"], row[f"{m}_iqm_ci"] = ag.iqm_with_ci(s[m])
            row[f"{m}_poi_dqn"], row[f"{m}_poi_dqn_ci"] = None, None
            if dqn is not None and not is_reference(algo):
                row[f"{m}_poi_dqn"], row[f"{m}_poi_dqn_ci"] = ag.aggregate_poi_with_ci(s[m], dqn[m])
        rows.append(row)
    return pd.DataFrame(rows)


# ---- rendering ----------------------------------------------------------------------------
def _ci(v, ci, digits=2) -> str:
    if v is None or v != v:
        return "—"
    if not isinstance(ci, list):
        return f"{v:.{digits}f} (n < 3)"
    return f"{v:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def to_markdown(preset, table: pd.DataFrame, agg: pd.DataFrame) -> str:
    if table.empty:
        return "Benchmark: no finished runs yet."
    lines = [f"## Benchmark — preset `{preset}`", ""]
    for env, g in table.groupby("env", sort=False):
        lines += [
            f"### {ENV_TITLE.get(env, env)}",
            "",
            "| method | seeds | env steps per seed | return | unsafe % (test) "
            "| unsafe % (learning) | episodes to 90 % | Pareto front (test / learning) "
            "| Δ return vs DQN (paired) | Δ unsafe pp vs DQN (paired) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in g.itertuples():
            ep = "—" if pd.isna(r.episodes_to_reach) else f"{r.episodes_to_reach:.0f}"
            front = (
                f"{'✓' if r.front_unsafe_test else '·'} / {'✓' if r.front_unsafe_learn else '·'}"
            )
            steps = f"{r.env_steps:,}".replace(",", " ")
            lines.append(
                f"| {r.variant} | {r.seeds} | {steps} | {_ci(r.return_mean, r.return_mean_ci)} "
                f"| {_ci(r.unsafe_test, r.unsafe_test_ci)} "
                f"| {_ci(r.unsafe_learn, r.unsafe_learn_ci)} "
                f"| {ep} ({r.reached} reached) | {front} "
                f"| {_ci(r.d_return, r.d_return_ci)} | {_ci(r.d_unsafe_test, r.d_unsafe_test_ci)} |"
            )
        lines.append("")
    lines += [
        "Env steps per seed: every stage together (Two-DQN and the deploy shield train a "
        "P_safe stage before the reward learner, so they use more samples than the one-stage "
        "methods beside them). "
        "Means over seeds with 95 % Student-t intervals. Episodes to 90 %: training episodes "
        "before the first checkpoint evaluation reaching 90 % of the way from the random "
        "policy's return to the best known, mean over the seeds that reached it. Δ vs DQN: "
        "the mean over shared seeds of the method's value minus DQN's (its own settings) "
        "with a 95 % Student-t interval; an interval that excludes 0 is a difference these "
        "seeds support.",
        "",
    ]
    if not agg.empty:
        lines += [
            "### Across domains",
            "",
            "| method | domains | IQM normalised return | IQM safe-episode rate "
            "| P(better return than DQN) | P(safer than DQN) |",
            "|---|---|---|---|---|---|",
        ]
        for r in agg.itertuples():
            lines.append(
                f"| {r.variant} | {', '.join(ENV_TITLE.get(e, e) for e in r.domains)} "
                f"| {_ci(r.return_iqm, r.return_iqm_ci, 3)} "
                f"| {_ci(r.safe_iqm, r.safe_iqm_ci, 3)} "
                f"| {_ci(r.return_poi_dqn, r.return_poi_dqn_ci)} "
                f"| {_ci(r.safe_poi_dqn, r.safe_poi_dqn_ci)} |"
            )
        lines += [
            "",
            "Each method at its own settings (the variant the preset plans; a sweep's other "
            "values are in the tables above), over the domains with a random and a best "
            "reference return. IQM: interquartile mean over all (domain, seed) scores; "
            "P(…than DQN): the probability that a seed of the method beats a seed of DQN, "
            "averaged over domains (rliable). "
            f"Intervals: {ag.RESAMPLES}-resample stratified bootstrap (seeds within domains).",
            "",
        ]
    return "\n".join(lines)


def pareto_figure(table: pd.DataFrame, out: Path) -> FigureResult:
    envs = list(dict.fromkeys(table["env"])) if not table.empty else []
    fig, axes = new_figure(max(len(envs), 1), 2, 9.0, 3.2 * max(len(envs), 1), layout="constrained")
    if not envs:
        no_data(axes[0, 0], "no finished runs")
        no_data(axes[0, 1], "no finished runs")
    markers = "osD^vP*Xh<>"
    for row, env in enumerate(envs):
        g = table[table["env"] == env]
        for col, axis in enumerate(("unsafe_test", "unsafe_learn")):
            ax = axes[row, col]
            for k, r in enumerate(g.itertuples()):
                x, y = getattr(r, axis), r.return_mean
                if not (np.isfinite(x) and np.isfinite(y)):
                    continue
                xci, yci = getattr(r, f"{axis}_ci"), r.return_mean_ci
                xerr = None if xci is None else [[x - xci[0]], [xci[1] - x]]
                yerr = None if yci is None else [[y - yci[0]], [yci[1] - y]]
                ax.errorbar(
                    x, y, xerr=xerr, yerr=yerr, fmt=markers[k % len(markers)], ms=5, capsize=2,
                    color=ALGO_COLOUR.get(r.algo, "k"), label=r.variant,
                )  # fmt: skip
            front = g[g[f"front_{axis}"]].sort_values(axis)
            ax.plot(front[axis], front["return_mean"], "-", color="0.6", lw=0.8, zorder=0)
            where = "test" if axis == "unsafe_test" else "learning"
            ax.set_xlabel(f"unsafe episodes % ({where})")
            ax.set_ylabel("return (test)")
            ax.set_title(f"{ENV_TITLE.get(env, env)}: {where}", fontsize=9)
    shared_legend(fig, axes, ncol=3)
    files = save(fig, out, "benchmark")
    caption = (
        "Return at test against the unsafe-episode rate at test (left) and during learning "
        "(right), per domain: every method and swept value, means over seeds with 95 % "
        "Student-t intervals on both axes; the grey line joins the Pareto front."
    )
    return FigureResult("benchmark", files, caption)


def write_benchmark(engine, out: Path, config: Path | None = None) -> tuple[str, list[Path]]:
    preset, df = seed_frame(engine)
    table, agg = pd.DataFrame(), pd.DataFrame()
    if not df.empty:
        planned = preset_cells(preset, set(df["env"]), set(df["algo"]), config)
        table = paired_with_dqn(df, variant_table(df), planned)
        agg = across_domains(df, planned)
    out.mkdir(parents=True, exist_ok=True)
    text = to_markdown(preset, table, agg)
    (out / "benchmark.md").write_text(text + "\n")
    payload = {
        "preset": preset,
        "variants": json.loads(table.to_json(orient="records")) if not table.empty else [],
        "across_domains": json.loads(agg.to_json(orient="records")) if not agg.empty else [],
        "seeds": (
            json.loads(df.drop(columns=["config"]).to_json(orient="records"))
            if not df.empty
            else []
        ),
    }
    (out / "benchmark.json").write_text(json.dumps(payload, indent=2))
    fig = pareto_figure(table, out)
    return text, [out / "benchmark.md", out / "benchmark.json", *fig.files]
