"""The best trial as a ready-to-paste experiments.toml fragment, and as JSON.

Every knob, training settings and algorithm knobs alike, goes into
``[presets.P.domains.D.algos.A]``, the most specific of the preset's layers: a training
setting there is the tuned algorithm's own and leaves the domain's other algorithms as
they are (the algorithms whose layers start from A's — the shields on Two-DQN's stage 1 —
read it too, and the fragment says so). The
table records the design seeds as its ``design_seeds`` (metadata, no part of any
configuration hash), so the reports never call the seeds the search chose on held out; a
comment line above it names the trial count and the objective.
"""

from __future__ import annotations

import json
from typing import Any

from safecli.algorithms import ALGORITHMS
from safecli.tune.search import TrialResult, TuneResult


def seed_text(seeds: list[int]) -> str:
    """``[0, 1, 2, 3, 4, 7]`` → ``0-4,7``."""
    parts, run = [], []
    for s in sorted(seeds):
        if run and s == run[-1] + 1:
            run.append(s)
            continue
        if run:
            parts.append(_span(run))
        run = [s]
    if run:
        parts.append(_span(run))
    return ",".join(parts)


def _span(run: list[int]) -> str:
    return str(run[0]) if len(run) == 1 else f"{run[0]}-{run[-1]}"


def objective_text(result: TuneResult) -> str:
    req = result.request
    if req.objective == "safe-return":
        return f"safe-return (mean unsafe <= {req.max_unsafe:g} %)"
    return req.objective


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    return json.dumps(v)  # a TOML basic string


def fragment(result: TuneResult) -> str:
    req, best = result.request, result.best
    assert best is not None
    heirs = [a for a, spec in ALGORITHMS.items() if spec.layers_from == req.algo]
    lines = [
        f"# {req.trials} trials on design seeds {seed_text(req.seeds)}, objective "
        f"{objective_text(result)}",
        f"# {req.algo} best: trial {best.slot + 1} of study {result.study_name} "
        f"({best.config_hash}); on the design seeds ({best.score.phase}) return "
        f"{best.score.mean_return:.6g}, unsafe {best.score.mean_unsafe:.4g} %",
    ]
    if heirs:
        lines.append(f"# also read by {', '.join(heirs)} (their tables start from {req.algo}'s)")
    lines += [
        f"[presets.{req.preset}.domains.{req.env}.algos.{req.algo}]",
        *(_line(k, v, result.base_values) for k, v in best.params.items()),
        f"design_seeds = {toml_value(_design_seeds(req.seeds))}",
    ]
    return "\n".join(lines) + "\n"


def _design_seeds(seeds: list[int]) -> list[int | str]:
    """As the preset's tables write them: a lone seed an integer, a run of seeds "a-b"."""
    return [part if "-" in part else int(part) for part in seed_text(seeds).split(",")]


def _line(knob: str, value: Any, before: dict[str, Any]) -> str:
    """``knob = value``, with the cell's value before the search where it changed."""
    text = f"{knob} = {toml_value(value)}"
    if knob in before and before[knob] != value:
        was = before[knob]
        text += f"  # was {'unset' if was is None else toml_value(was)}"
    return text


def _trial_json(t: TrialResult) -> dict[str, Any]:
    return {
        "trial": t.slot + 1,
        "params": t.params,
        "config_hash": t.config_hash,
        "phase": t.score.phase,
        "mean_return": t.score.mean_return,
        "mean_unsafe": t.score.mean_unsafe,
        "seed_returns": {str(k): v for k, v in sorted(t.score.seed_returns.items())},
        "seed_unsafe": {str(k): v for k, v in sorted(t.score.seed_unsafe.items())},
        "trained_seeds": t.trained_seeds,
    }


def as_json(result: TuneResult) -> dict[str, Any]:
    req, best = result.request, result.best
    return {
        "study": result.study_name,
        "storage": result.storage,
        "env": req.env,
        "algo": req.algo,
        "preset": req.preset,
        "theta": req.theta,
        "space": {req.space.name: req.space.describe()},
        "design_seeds": list(req.seeds),
        "trials": req.trials,
        "objective": req.objective,
        "max_unsafe": req.max_unsafe if req.objective == "safe-return" else None,
        "base_config_hash": result.base_hash,
        "base_values": result.base_values,
        "finished": [_trial_json(t) for t in result.trials],
        "failed": result.failed,
        "best": None if best is None else _trial_json(best),
        "fragment": None if best is None else fragment(result),
    }
