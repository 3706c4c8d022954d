"""`safecli tune`: the search loop. Each trial is an ordinary run of the store.

A trial's settings are the cell's (experiments.toml, ``--preset``, ``--set``) with the
proposed knob values on top; the resulting `RunSpec` trains through
`safecli.runner.scheduling.run_specs`, the path ``safecli run`` takes, on the design seeds.
A configuration hash the store already has finished runs for is not trained again, so a
repeated proposal, a resumed study or a trial equal to an earlier ``run`` costs nothing.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from safecli.algorithms import masked_algorithms
from safecli.config import ConfigError, RunSpec, expand_runs
from safecli.tune import objective as obj
from safecli.tune import study as st
from safecli.tune.space import TRAIN_KNOBS, Choice, SearchSpace, apply

MAX_TRIALS = 10_000


@dataclass(frozen=True)
class TuneRequest:
    """What one ``safecli tune`` command asks for (checked by `plan`)."""

    env: str
    algo: str
    space: SearchSpace
    trials: int
    seeds: list[int]
    preset: str
    objective: str = "safe-return"
    max_unsafe: float = 1.0  # percent, for objective "safe-return"
    theta: float | None = None
    sampler_seed: int = 0


@dataclass(frozen=True)
class TrialResult:
    slot: int
    params: dict[str, Any]
    config_hash: str
    score: obj.Score
    trained_seeds: list[int]


@dataclass
class TuneResult:
    request: TuneRequest
    study_name: str
    storage: str  # masked URL
    base_hash: str
    base_values: dict[str, Any] = field(default_factory=dict)  # the knobs' values before
    trials: list[TrialResult] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)

    @property
    def best(self) -> TrialResult | None:
        if not self.trials:
            return None
        scores = [t.score for t in self.trials]
        return self.trials[obj.best_index(scores, self.request.objective, self.request.max_unsafe)]


def base_spec(exp, req: TuneRequest) -> RunSpec:
    """The cell the trials start from: its settings before the space's knobs."""
    masked = req.algo in masked_algorithms()
    specs = expand_runs(exp, [req.env], [req.algo], req.preset, [req.theta] if req.theta else None)
    if masked and len(specs) != 1:
        thetas = ", ".join(f"{s.theta:g}" for s in specs)
        raise ConfigError(f"{req.algo} has several θ here ({thetas}): give one with --theta")
    if not masked and req.theta is not None:
        raise ConfigError(f"--theta: {req.algo} is not masked")
    return specs[0]


def identity(req: TuneRequest, base: RunSpec) -> dict[str, Any]:
    """What makes two commands the same study (the trial count does not: more trials
    continue it)."""
    out = {
        "env": req.env,
        "algo": req.algo,
        "preset": req.preset,
        "theta": base.theta,
        "base_config_hash": base.config_hash,
        "space": {req.space.name: req.space.describe()},
        "design_seeds": list(req.seeds),
        "objective": req.objective,
        "sampler_seed": req.sampler_seed,
    }
    if req.objective == "safe-return":
        out["max_unsafe"] = req.max_unsafe
    return out


def study_name(req: TuneRequest, attrs: dict[str, Any]) -> str:
    digest = hashlib.sha256(json.dumps(attrs, sort_keys=True).encode()).hexdigest()[:12]
    return f"{req.env}-{req.algo}-{req.preset}-{digest}"


def suggest(trial, space: SearchSpace) -> dict[str, Any]:
    params = {}
    for knob, dom in space.knobs.items():
        if isinstance(dom, Choice):
            params[knob] = trial.suggest_categorical(knob, list(dom.values))
        elif dom.is_int:
            params[knob] = trial.suggest_int(
                knob, dom.low, dom.high, log=dom.log, step=dom.step or 1
            )
        else:
            params[knob] = trial.suggest_float(knob, dom.low, dom.high, log=dom.log, step=dom.step)
    return params


def run_tune(
    req: TuneRequest,
    exp,
    *,
    db_url: str,
    results_dir: Path,
    study_db: str | None = None,
    jobs: int = 1,
    quiet: bool = False,
    say: Callable[[str], None] = print,
) -> TuneResult:
    """Run the study until ``req.trials`` trials have finished (resuming a stored one)."""
    from safecli.store.engine import mask_url

    optuna = st.require_optuna()
    base = base_spec(exp, req)
    req.space.check_for(req.algo)
    attrs = {**identity(req, base), "store": mask_url(db_url)}
    name = study_name(req, attrs)
    url = study_db or st.default_storage(results_dir)
    storage = st.open_storage(url)
    study = st.open_study(name, storage, obj.DIRECTIONS[req.objective], attrs)
    before = {k: _value_of(base, k) for k in req.space.knobs}
    result = TuneResult(req, name, mask_url(url), base.config_hash, before)
    say(f"tune: study {name} in {mask_url(url)}")

    constrained = req.objective == "safe-return"
    while True:
        done, unfinished = st.slots(study)
        needed = [s for s in range(req.trials) if s not in done]
        if not needed:
            break
        batch = []
        for slot in needed[:jobs]:
            sampler = st.sampler_for(req.sampler_seed, slot, constrained)
            if slot in unfinished:  # proposed before, cut off or failed: the same settings
                sampler = optuna.samplers.PartialFixedSampler(unfinished[slot].params, sampler)
            slot_study = st.reload(study, storage, sampler)
            trial = slot_study.ask()
            trial.set_user_attr(st.SLOT, slot)
            params = suggest(trial, req.space)
            where = f"space {req.space.name}, trial {slot + 1}"
            try:
                spec = apply(base, params, where)
            except ConfigError:
                slot_study.tell(trial, state=optuna.trial.TrialState.FAIL)
                raise
            batch.append((slot, slot_study, trial, params, spec))
        failed = _train_and_score(batch, req, db_url, results_dir, jobs, quiet, say, result)
        if failed:
            break
    done, _ = st.slots(study)
    result.trials = [_from_frozen(done[s]) for s in sorted(done) if s < req.trials]
    return result


def _train_and_score(batch, req, db_url, results_dir, jobs, quiet, say, result) -> bool:
    from safecli.runner.scheduling import run_specs
    from safecli.store.engine import make_engine

    optuna = st.require_optuna()
    fail = optuna.trial.TrialState.FAIL
    unique = {b[4].config_hash: b[4] for b in batch}
    try:
        ran = run_specs(
            list(unique.values()),
            seeds_override=req.seeds,
            n_seeds=None,
            db=db_url,
            results_dir=results_dir,
            jobs=jobs,
            executor="local",
            address=None,
            dry_run=False,
            quiet=quiet,
        )
    except BaseException:
        for _, slot_study, trial, _, _ in batch:
            slot_study.tell(trial, state=fail)
        raise
    rows = {r["config_hash"]: r for r in ran.jobs}
    engine = make_engine(db_url, create=False)
    try:
        for slot, slot_study, trial, params, spec in batch:
            row = rows[spec.config_hash]
            try:
                if row["error"]:
                    raise LookupError(row["error"])
                score = obj.score(engine, spec, req.seeds)
            except LookupError as e:
                slot_study.tell(trial, state=fail)
                first = (str(e).strip().splitlines() or [type(e).__name__])[0]
                result.failed.append(f"trial {slot + 1} ({spec.config_hash}) failed: {first}")
                continue
            trained = sorted(set(row["trained_seeds"]))
            for key, value in _attrs(spec, score, trained).items():
                trial.set_user_attr(key, value)
            if req.objective == "safe-return":  # an undefined rate (no decided episode) fails
                unsafe = 100.0 if math.isnan(score.mean_unsafe) else score.mean_unsafe
                st.constrain(trial, unsafe - req.max_unsafe)
            slot_study.tell(trial, score.value(req.objective))
            say(_line(slot, req, params, score, trained))
    finally:
        engine.dispose()
    return bool(result.failed)


def _value_of(spec: RunSpec, knob: str) -> Any:
    return getattr(spec.train if knob in TRAIN_KNOBS else spec.algo_settings, knob)


def _attrs(spec: RunSpec, score: obj.Score, trained: list[int]) -> dict[str, Any]:
    return {
        "config_hash": spec.config_hash,
        "phase": score.phase,
        "mean_return": score.mean_return,
        "mean_unsafe": score.mean_unsafe,
        "seed_returns": {str(k): v for k, v in score.seed_returns.items()},
        "seed_unsafe": {str(k): v for k, v in score.seed_unsafe.items()},
        "trained_seeds": trained,
    }


def _from_frozen(t) -> TrialResult:
    a = t.user_attrs
    score = obj.Score(
        mean_return=a["mean_return"],
        mean_unsafe=a["mean_unsafe"],
        seed_returns={int(k): v for k, v in a["seed_returns"].items()},
        seed_unsafe={int(k): v for k, v in a["seed_unsafe"].items()},
        phase=a["phase"],
    )
    return TrialResult(a[st.SLOT], dict(t.params), a["config_hash"], score, a["trained_seeds"])


def _line(slot: int, req: TuneRequest, params: dict, score: obj.Score, trained: list) -> str:
    shown = " ".join(f"{k}={_plain(v)}" for k, v in params.items())
    how = f"trained {len(trained)} seed(s)" if trained else "finished runs reused"
    return (
        f"tune: trial {slot + 1}/{req.trials}: {shown} → return {score.mean_return:.4g}, "
        f"unsafe {score.mean_unsafe:.3g} % ({how})"
    )


def _plain(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
