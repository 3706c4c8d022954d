"""The calibration figure of ``safecli report mask``: learned P_safe against rollouts.

One panel per domain, one series per masked cell. P_safe is near 1 almost everywhere, so
both axes show the failure probability ``1 − P`` on a log scale: the predicted one (the
bin's mean of ``1 − P_safe``) against the share of Monte-Carlo rollouts that did not reach
a goal, with its 95 % Wilson interval (and, dotted, the share that ended unsafe). Points
above the diagonal: the mask is optimistic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safecli.report.plotting import ALGO_COLOUR, ALGO_LABEL, ENV_TITLE, new_figure, no_data, save

FLOOR = 1e-4  # where 0 is drawn on the log axes


def calibration_figure(report: list[dict], out: Path) -> list[Path]:
    envs = sorted({e["env"] for e in report}) or ["(none)"]
    fig, axes = new_figure(1, len(envs), 4.2 * len(envs), 4.0, layout="constrained")
    for ax, env in zip(axes[0], envs, strict=True):
        cells = [e for e in report if e["env"] == env and "pooled" in e]
        if not cells:
            no_data(ax, "no masked run with a kept policy")
            ax.set_title(ENV_TITLE.get(env, env))
            continue
        for e in cells:
            rows = e["pooled"]["calibration"]
            x = np.array([max(1 - r["mean_p_learned"], FLOOR) for r in rows])
            y = np.array([max(1 - r["success_rate"], FLOOR) for r in rows])
            lo = np.array([max(1 - r["wilson_hi"], FLOOR) for r in rows])
            hi = np.array([max(1 - r["wilson_lo"], FLOOR) for r in rows])
            label = f"{ALGO_LABEL.get(e['algo'], e['algo'])} θ={e['theta']:g}"
            ax.errorbar(
                x,
                y,
                yerr=[y - lo, hi - y],
                fmt="o-",
                capsize=3,
                label=label,
                color=ALGO_COLOUR.get(e["algo"]),
            )
            # Collisions alone: where the safest policy mostly times out (Urban's
            # standstill), the goal-based curve shows timeouts, this one the crash risk.
            crash = np.array([max(r["unsafe_rate"], FLOOR) for r in rows])
            ax.plot(x, crash, "x:", color=ALGO_COLOUR.get(e["algo"]), label=f"{label}: unsafe")
        ax.plot([FLOOR, 1], [FLOOR, 1], color="0.6", lw=1, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(FLOOR / 2, 1.5)
        ax.set_ylim(FLOOR / 2, 1.5)
        ax.set_xlabel("predicted 1 − P_safe (bin mean)")
        ax.set_ylabel("rollouts not reaching a goal")
        ax.set_title(ENV_TITLE.get(env, env))
        ax.legend(fontsize=8, title="error bars: 95 % Wilson", title_fontsize=8)
    return save(fig, out, "mask_calibration")
