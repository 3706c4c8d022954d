"""``safecli evaluate`` and ``safecli watch``: use a finished run's kept policy again.

A re-evaluation runs the kept policy (optionally at another θ) for N episodes drawn from
``SeedSequence([seed, 3, eval_seed])`` — never the final evaluation's stream
``[seed, 2]`` unless asked for that exactly — and stores the summary as a new row of the
``evaluations`` table; the run's own final numbers are never touched. The same settings
asked for again give the same episodes, so the stored row is reused, not duplicated. ``checkpoint``
picks the kept network: the last iterate, or the best checkpoint a ``deploy_best`` run
also keeps.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from safecli.algorithms import learns_network
from safecli.core.layout import LAST, policy_path
from safecli.core.seeding import Stream, stream_seed
from safecli.domains import get_domain
from safecli.domains.base import OUTCOME_NAMES, RowRNG
from safecli.runner.evaluation import evaluate
from safecli.runner.policies import Policy, load_policy, run_identity
from safecli.store import runs as store
from safecli.store.runs import METRIC_FIELDS, utcnow
from safecli.store.schema import FINISHED, Run

EVAL_STREAM = Stream.REEVALUATION  # never a checkpoint's or the final evaluation's


class PolicyUnavailable(ValueError):
    """The run cannot be re-used: unknown, unfinished, or it kept no policy."""


def finished_run(engine, run_id: int) -> Run:
    run = store.get_run(engine, run_id)
    if run is None:
        raise PolicyUnavailable(f"no run {run_id} in this database")
    if run.status != FINISHED:
        raise PolicyUnavailable(f"run {run_id} is {run.status}, not finished")
    return run


def run_policy(
    engine, run_id: int, results_dir: Path, checkpoint: str = LAST
) -> tuple[Run, Policy]:
    run = finished_run(engine, run_id)
    path = policy_path(results_dir, run_id, checkpoint)
    if not path.exists():
        if checkpoint != LAST:
            why = "only a run with deploy_best = true keeps one"
        elif not learns_network(run.algo):
            why = f"{run.algo} learns a table and keeps no policy"
        else:
            why = "no file"
        raise PolicyUnavailable(f"run {run_id} kept no {checkpoint} policy ({path}: {why})")
    return run, load_policy(path, results_dir=results_dir, expect=run_identity(run))


def check_theta_for(policy: Policy, theta: float | None) -> None:
    if theta is not None and not policy.masked:
        raise PolicyUnavailable(f"--theta: {policy.meta['algo']} uses no safety mask")


def reevaluate(
    engine,
    run_id: int,
    results_dir: Path,
    *,
    theta: float | None = None,
    episodes: int | None = None,
    eval_seed: int = 0,
    mask_rule: str | None = None,
    checkpoint: str = LAST,
) -> dict:
    """Evaluate run ``run_id``'s kept policy; store and return the summary (with its id).
    ``mask_rule``: deploy under another rule than the run's (`agents.mask_rules`);
    ``checkpoint``: the kept network, ``last`` or ``best``."""
    run, policy = run_policy(engine, run_id, results_dir, checkpoint)
    check_theta_for(policy, theta)
    if mask_rule is not None and not policy.masked:
        raise PolicyUnavailable(f"--mask-rule: {policy.meta['algo']} uses no safety mask")
    if episodes is None:
        episodes = int(json.loads(run.config_json)["train"]["final_episodes"])
    used_theta = policy.theta if theta is None else float(theta)
    if policy.masked:  # the rule is always named: leaving it out means the run's own
        mask_rule = mask_rule or policy.mask_rule
    key = {
        "run_id": run_id,
        "theta": used_theta if policy.masked else None,
        "mask_rule": mask_rule,
        "checkpoint": None if checkpoint == LAST else checkpoint,  # NULL: the last iterate
        "eval_seed": eval_seed,
        "episodes": episodes,
    }
    stored = stored_evaluation(engine, key)
    if stored is None and mask_rule is not None and mask_rule == policy.mask_rule:
        stored = stored_evaluation(engine, {**key, "mask_rule": None})  # stored unnamed
    if stored is not None:  # the same episodes of the same policy: the same numbers
        return stored
    t0 = time.time()
    result = evaluate(
        get_domain(run.env),
        policy.deployment(used_theta, mask_rule),
        episodes,
        stream_seed(run.seed, EVAL_STREAM, eval_seed),
        gamma=policy.meta["gamma"],
        options=policy.meta["options"],
    )
    row = {k: result[k] for k in METRIC_FIELDS if k in result and k not in ("stage",)}
    row.pop("extra_json", None)
    row.update(key, created_at=utcnow(), wall_seconds=time.time() - t0)
    row["evaluation_id"] = store.add_evaluation(engine, row)
    row["created_at"] = row["created_at"].isoformat()
    row["repeat"] = False
    return row


def stored_evaluation(engine, key: dict) -> dict | None:
    """The evaluation already stored for exactly these settings (run, θ, rule, kept
    network, evaluation stream, episodes), as `reevaluate` returns it with ``repeat``
    True; None if there is none. Evaluating again would draw the same episodes with the
    same policy, so a repeated call reuses the row instead of storing a duplicate."""
    row = store.find_evaluation(engine, key)
    if row is None:
        return None
    row["evaluation_id"] = row.pop("id")
    row["created_at"] = row["created_at"].isoformat()
    row["repeat"] = True
    return row


# ---- watch ------------------------------------------------------------------------------
FRAMES_PER_EPISODE = 40  # default; longer episodes are drawn every k-th step


def watch(
    engine,
    run_id: int,
    results_dir: Path,
    *,
    episodes: int = 1,
    eval_seed: int = 0,
    theta: float | None = None,
    gif: Path | None = None,
    fps: int = 10,
    frames_per_episode: int = FRAMES_PER_EPISODE,
    checkpoint: str = LAST,
) -> tuple[list[dict], Path | None]:
    """Play ``episodes`` episodes of the kept policy one at a time; draw them into ``gif``
    with the domain's own ``render_frame`` (matplotlib; written by Pillow)."""
    run, policy = run_policy(engine, run_id, results_dir, checkpoint)
    check_theta_for(policy, theta)
    domain = get_domain(run.env)
    gen = np.random.default_rng(stream_seed(run.seed, EVAL_STREAM, eval_seed))
    summaries, frames = [], []
    for _ in range(episodes):
        sim = domain.make_sim(1, evaluation=True, **policy.meta["options"])
        rng = RowRNG(gen, 1)
        sim.reset(rng)
        trace = [sim.get_state()]
        ret, discount, outcome = 0.0, 1.0, None
        while outcome is None:
            action, _ = policy(sim.observe(), sim.state, theta)
            result = sim.step(action, rng)
            ret += discount * float(result.reward[0])
            discount *= policy.meta["gamma"]
            trace.append(sim.get_state())
            if result.done[0]:
                outcome = OUTCOME_NAMES[int(result.outcome[0])]
        summaries.append({"outcome": outcome, "return": ret, "steps": len(trace) - 1})
        if gif is not None:
            every = max(1, int(np.ceil(len(trace) / frames_per_episode)))
            cuts = [*range(1, len(trace), every), len(trace)]
            frames.extend(sim.render_frame(trace[:k]) for k in cuts)
    if gif is not None:
        write_gif(gif, frames, fps)
    return summaries, gif


def write_gif(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """Atomic: Pillow writes a temporary file that is then renamed into place."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.gif")
    images = [Image.fromarray(f) for f in frames]
    try:
        images[0].save(
            tmp, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
        )
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)  # a failed write leaves no half file behind
