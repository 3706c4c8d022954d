"""Figure 6: the structure of the masked algorithms, as the schedules they actually ran with.

The paper's Figure 6 is a diagram of Two-DQN and Joint-DQN. Here it is a data figure drawn
from each run's stored configuration (``runs.config_json``, the settings that entered its
identity), with the trainers' own schedule function (`safecli.core.schedules.linear`):

- ε, the exploration rate (Two-DQN: stage 1's own ε schedule, then stage 2's);
- γ_safe, the discount of the safety MDP, rising from γ to 1 (right axis);
- β, Joint-DQN's probability of ignoring the mask, decaying from 1 to 0;
- the stage boundary of Two-DQN (dashed): P_safe is learned before it, Q after it.

One row per domain with finished masked runs (the preset the other figures show, the
configuration run last), one column per masked algorithm.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter, MaxNLocator

from safecli.algorithms import ALGORITHMS, JointSchedule, paper_masked_algorithms
from safecli.core.schedules import linear
from safecli.report.plotting import (
    ALGO_LABEL,
    ENV_TITLE,
    FigureResult,
    kilo,
    new_figure,
    no_data,
    save,
    shared_legend,
)
from safecli.report.select import latest_config, pick_preset
from safecli.store.queries import runs_frame

MASKED = paper_masked_algorithms()
POINTS = 400
CAPTION = (
    "The schedules each masked algorithm ran with, from the stored configuration of its "
    "runs: exploration rate ε, Joint-DQN's β (probability of acting unmasked) and, on the "
    "right axis, the safety discount γ_safe. Two-DQN learns P_safe up to the dashed stage "
    "boundary and then Q, masked by the frozen P_safe; Joint-DQN learns both at once."
)


def schedules(algo: str, cfg: dict, domain_gamma: float) -> dict:
    """The curves of one configuration over its total env steps.

    Returns ``{"steps": x, "eps": y, "beta": y | None, "gamma_safe": y | None,
    "boundary": step | None}``."""
    t, a = cfg["train"], cfg["algo_settings"]
    gamma = t["gamma"] if t.get("gamma") is not None else domain_gamma

    def gamma_safe(step: float, budget: int) -> float:
        if not a.get("anneal_gamma_safe", True):
            return 1.0
        return linear(gamma, 1.0, a["gamma_safe_fraction"], step, budget)

    budget = t["train_steps"]
    spec = ALGORITHMS.get(algo)
    if spec and spec.shares_stage1:  # a P_safe stage 1, then stage 2
        s1 = a.get("stage1_steps") or budget
        x = np.linspace(0, s1 + budget, POINTS)
        eps = [
            linear(t["eps_start"], a["safety_eps_end"], a["safety_eps_fraction"], s, s1)
            if s <= s1
            else linear(t["eps_start"], t["eps_end"], t["eps_fraction"], s - s1, budget)
            for s in x
        ]
        g = [gamma_safe(s, s1) if s <= s1 else np.nan for s in x]
        return {
            "steps": x,
            "eps": np.array(eps),
            "beta": None,
            "gamma_safe": np.array(g),
            "boundary": s1,
        }
    x = np.linspace(0, budget, POINTS)
    eps = np.array([linear(t["eps_start"], t["eps_end"], t["eps_fraction"], s, budget) for s in x])
    if spec and JointSchedule in spec.blocks:  # the mask phased in by β
        beta = np.array([linear(1.0, 0.0, a["beta_fraction"], s, budget) for s in x])
        g = np.array([gamma_safe(s, budget) for s in x])
        return {"steps": x, "eps": eps, "beta": beta, "gamma_safe": g, "boundary": None}
    return {"steps": x, "eps": eps, "beta": None, "gamma_safe": None, "boundary": None}


def _configs(engine):
    """Per (env, algo): the configuration a figure shows, with its run ids."""
    runs = runs_frame(engine, with_config=True)
    if runs.empty:
        return {}, None
    runs = runs[(runs["status"] == "finished") & runs["algo"].isin(MASKED)]
    preset = pick_preset(runs)
    if preset is None:
        return {}, None
    runs = latest_config(runs[runs["preset"] == preset])
    out = {}
    for (env, algo), g in runs.groupby(["env", "algo"]):
        out[(env, algo)] = (json.loads(g["config_json"].iloc[-1]), sorted(g["run_id"].tolist()))
    return out, preset


def figure6(engine, out: Path) -> FigureResult:
    """Draw Figure 6 (schedules of the masked algorithms) and write fig6.png/.pdf."""
    from safecli.domains.registry import DOMAINS

    configs, preset = _configs(engine)
    envs = [e for e in DOMAINS if any((e, a) in configs for a in MASKED)]
    algos = [a for a in MASKED if any((e, a) in configs for e in envs)]
    if not envs:
        fig, axes = new_figure(1, 1, 6.0, 3.0, layout="constrained")
        no_data(axes[0, 0], "no finished masked runs in this database")
        note = "no finished Two-DQN, Joint-DQN or VI-DQN run"
        return FigureResult("fig6", save(fig, out, "fig6"), CAPTION, notes=[note])
    fig, axes = new_figure(
        len(envs), len(algos), 4.4 * len(algos), 2.6 * len(envs) + 0.6, layout="constrained"
    )
    run_ids: list[int] = []
    for r, env in enumerate(envs):
        for c, algo in enumerate(algos):
            ax = axes[r, c]
            ax.set_title(f"{ENV_TITLE.get(env, env)} — {ALGO_LABEL.get(algo, algo)}", fontsize=9)
            if (env, algo) not in configs:
                no_data(ax, f"no finished {ALGO_LABEL.get(algo, algo)} run")
                continue
            cfg, ids = configs[(env, algo)]
            run_ids += ids
            _draw(ax, schedules(algo, cfg, DOMAINS[env].gamma))
    shared_legend(fig, axes)
    notes = [f"schedules of preset {preset}, from {len(run_ids)} finished runs' configuration"]
    return FigureResult(
        "fig6", save(fig, out, "fig6"), CAPTION, notes=notes, run_ids=sorted(run_ids)
    )


def _draw(ax, s: dict) -> None:
    x = s["steps"]
    ax.plot(x, s["eps"], color="tab:blue", label="ε (exploration)")
    if s["beta"] is not None:
        ax.plot(x, s["beta"], color="tab:green", label="β (unmasked share)")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("env steps")
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.xaxis.set_major_formatter(FuncFormatter(kilo))
    ax.set_ylabel("ε, β")
    ax.grid(alpha=0.3)
    if s["gamma_safe"] is not None:
        right = ax.twinx()
        line = right.plot(x, s["gamma_safe"], color="tab:red", ls="-.", label="γ_safe")[0]
        lo = float(np.nanmin(s["gamma_safe"]))
        right.set_ylim(lo - 0.05 * (1 - lo) - 1e-3, 1.0 + 0.05 * (1 - lo) + 1e-3)
        right.set_ylabel("γ_safe", color="tab:red")
        ax.plot([], [], color=line.get_color(), ls="-.", label="γ_safe (right axis)")
    if s["boundary"] is not None:
        ax.axvline(s["boundary"], color="black", ls="--", lw=1, label="stage boundary")
