"""``safecli report mask``: how good each learned (or VI) safety mask is, from kept policies.

Per cell (domain, algorithm, θ — the cells Table 1 shows) and pooled over its seeds:

- against the value-iteration mask, where the domain has a model and the mask is learned:
  false-safe and false-unsafe rates on the states the policy visits at test time, the
  fallback rate of both masks, and where the disagreements sit (by decisions before the
  episode's end and by the domain's distance to the hazard);
- for every masked cell: the calibration of P_safe against Monte-Carlo rollouts
  (`safecli.diagnostics.calibration`, Wilson intervals; a figure and a table), and the share
  of unsafe test episodes whose action k = 1 … 5 decisions before the end passed the mask.

The measuring — loading each run's kept policy (``<results>/policies/run-ID.pt``; runs
without one are listed as such) and rolling episodes out — is
`safecli.diagnostics.cells.diagnose_cells`; this module only renders its result into
``mask.md``, ``mask.json`` and ``mask_calibration.png``/``.pdf``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from safecli.report.names import domain_title, label
from safecli.report.select import theta_label


def write_mask_report(data: dict, out: Path) -> str:
    """Write mask.json / mask.md / the calibration figure of ``diagnose_cells``' result;
    return the Markdown and the files written."""
    from safecli.report.fig_calibration import calibration_figure

    out.mkdir(parents=True, exist_ok=True)
    report = data["cells"]
    (out / "mask.json").write_text(json.dumps(data, indent=1))
    fig = calibration_figure(report, out)
    md = to_markdown(report, data["budget"], data["checkpoint"])
    (out / "mask.md").write_text(md)
    return md + f"\nmask: wrote {out / 'mask.md'}, {out / 'mask.json'}, " + ", ".join(map(str, fig))


def _pct(x) -> str:
    return "—" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{100 * x:.1f} %"


def to_markdown(report: list[dict], budget: dict, checkpoint: str = "last") -> str:
    """``budget``: the diagnostics' budget as a dict (``vars(Budget)``, as mask.json has it);
    ``checkpoint``: which kept policy of each run was diagnosed."""
    which = "best checkpoint" if checkpoint == "best" else "last iterate"
    lines = [
        "# Safety-mask diagnostics",
        "",
        f"Budget per seed: {budget['episodes']} recorded test episodes, {budget['pairs']} "
        f"sampled (state, action) pairs × {budget['rollouts']} Monte-Carlo rollouts (safest "
        "policy afterwards), k ≤ "
        f"{budget['k_max']}. Rates are pooled over the seeds of a cell. Policies: each "
        f"run's kept {which}.",
    ]
    if not report:
        lines += ["", "No finished masked runs in this database."]
    for e in report:
        title = (
            f"{domain_title(e['env'])} / {label(e['algo'])} {theta_label(e['theta'])} "
            f"({e['preset']})"
        )
        lines += ["", f"## {title}", ""]
        missing = [r["seed"] for r in e["runs"] if not r["kept"]]
        if missing:
            lines.append(f"Seeds without a kept policy (not diagnosed): {missing}.")
        if "pooled" not in e:
            continue
        c = e["pooled"]
        lines += [
            f"{c['seeds']} seed(s), {c['episodes']} episodes, {c['decisions']} decisions, "
            f"{c['unsafe_episodes']} unsafe. Fallback rate {_pct(c['fallback_rate'])}. "
            "Median over decisions of the best / worst action's P_safe, per seed: "
            + ", ".join(
                f"{b:.5f} / {w:.5f}"
                for b, w in zip(c["best_p_median"], c["worst_p_median"], strict=True)
            )
            + ".",
        ]
        if "vs_vi" in c:
            lines += _vs_vi_lines(c)
        lines += _before_crash_lines(c["before_crash"])
        lines += _calibration_lines(c)
    return "\n".join(lines) + "\n"


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _vs_vi_lines(c: dict) -> list[str]:
    v = c["vs_vi"]
    lines = [
        "",
        _row("against the VI mask", "value"),
        "|---|---|",
        _row(
            "false safe (of the pairs VI calls unsafe)",
            f"{_pct(v['false_safe_rate'])} ({v['false_safe']} / {v['vi_unsafe_pairs']})",
        ),
        _row(
            "false unsafe (of the pairs VI calls safe)",
            f"{_pct(v['false_unsafe_rate'])} ({v['false_unsafe']} / {v['vi_safe_pairs']})",
        ),
        _row(
            "fallback: learned / VI on the same states",
            f"{_pct(c['fallback_rate'])} / {_pct(v['vi_fallback_rate'])}",
        ),
        _row("taken action unsafe by VI", _pct(v["taken_vi_unsafe_rate"])),
    ]
    for key, head in (("by_before_end", "decisions before the end"), ("by_feature", v["feature"])):
        if v.get(key):
            lines += ["", _row(head, "pairs", "false safe", "false unsafe"), "|---|---|---|---|"]
            lines += [
                _row(b["bin"], b["pairs"], _pct(b["false_safe_rate"]), _pct(b["false_unsafe_rate"]))
                for b in v[key]
            ]
    return lines


def _before_crash_lines(rows: list[dict]) -> list[str]:
    head = _row("k before the unsafe end", "episodes", "action passed the mask", "… the VI mask")
    lines = ["", head, "|---|---|---|---|"]
    for r in rows:
        lines.append(
            _row(r["k"], r["episodes"], _pct(r["allowed_share"]), _pct(r.get("vi_allowed_share")))
        )
    return lines


def _calibration_lines(c: dict) -> list[str]:
    lines = [
        "",
        f"Calibration ({c['calibration_pairs']} pairs; success = goal reached; 95 % Wilson):",
        "",
        _row(
            "P_safe bin",
            "pairs",
            "mean P_safe",
            "rollouts",
            "success",
            "95 % interval",
            "unsafe",
            "timeout",
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for b in c["calibration"]:
        lines.append(
            _row(
                b["bin"],
                b["pairs"],
                f"{b['mean_p_learned']:.4f}",
                b["rollouts"],
                f"{b['success_rate']:.4f}",
                f"[{b['wilson_lo']:.4f}, {b['wilson_hi']:.4f}]",
                _pct(b["unsafe_rate"]),
                _pct(b["timeout_rate"]),
            )
        )
    return lines
