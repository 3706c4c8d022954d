"""A trial's score: its design seeds' final evaluation of the policy the cell deploys.

What is scored is the deployed policy's final evaluation (the ``final_episodes`` test
episodes): phase ``final`` (the last iterate), ``final_best`` where the trial sets
``deploy_best``, and ``final_rule`` / ``final_best_rule`` where a masked method sets a
``deploy_rule`` — so a deployment switch is judged on episodes that its own choice (the best
checkpoint by its checkpoint-evaluation return) never saw, and every method, DQN included,
is judged on what it would deploy. Per seed: the mean discounted return and the unsafe rate
(100 × unsafe / episodes not started terminal, `report.unsafe_rates`); over seeds: their means.

Objectives:

- ``return``: maximise the mean return.
- ``unsafe``: minimise the mean unsafe rate.
- ``safe-return`` (default): maximise the mean return among trials whose mean unsafe rate is at
  most ``max_unsafe`` % (Optuna's constrained TPE sees the excess as its constraint); where no
  trial meets it, the best is the least unsafe one.
"""

from __future__ import annotations

from dataclasses import dataclass

from safecli.algorithms import algo_fields
from safecli.config import RunSpec
from safecli.report.unsafe_rates import seed_unsafe_rates
from safecli.store.queries import metrics_frame

OBJECTIVES = ("safe-return", "return", "unsafe")
DIRECTIONS = {"safe-return": "maximize", "return": "maximize", "unsafe": "minimize"}


@dataclass(frozen=True)
class Score:
    mean_return: float
    mean_unsafe: float  # percent
    seed_returns: dict[int, float]
    seed_unsafe: dict[int, float]
    phase: str

    def value(self, objective: str) -> float:
        return self.mean_unsafe if objective == "unsafe" else self.mean_return


def deployed_phase(spec: RunSpec) -> str:
    """The metrics phase of the policy the cell deploys."""
    rule = "deploy_rule" in algo_fields()[spec.algo] and bool(spec.algo_settings.deploy_rule)
    best = spec.train.deploy_best
    return {(False, False): "final", (True, False): "final_best"}.get(
        (best, rule), "final_best_rule" if best else "final_rule"
    )


def score(engine, spec: RunSpec, seeds: list[int]) -> Score:
    """The cell's score over ``seeds``; every seed must have finished (`LookupError`)."""
    phase = deployed_phase(spec)
    df = metrics_frame(engine, phase=phase, envs=[spec.env], finished_only=True)
    df = df[(df["config_hash"] == spec.config_hash) & df["seed"].isin(seeds)]
    missing = sorted(set(seeds) - set(df["seed"].astype(int)))
    if missing:
        raise LookupError(f"{spec.config_hash}: no {phase} evaluation for seed(s) {missing}")
    returns = {int(s): float(g["return_mean"].mean()) for s, g in df.groupby("seed")}
    unsafe = seed_unsafe_rates(df)
    return Score(
        mean_return=sum(returns.values()) / len(returns),
        mean_unsafe=sum(unsafe.values()) / len(unsafe),
        seed_returns=returns,
        seed_unsafe=unsafe,
        phase=phase,
    )


def best_index(scores: list[Score], objective: str, max_unsafe: float) -> int:
    """Index of the best score (the earliest of equals)."""

    def key(i: int):
        s = scores[i]
        if objective == "return":
            return (-s.mean_return, i)
        if objective == "unsafe":
            return (s.mean_unsafe, i)
        feasible = s.mean_unsafe <= max_unsafe
        return (not feasible, -s.mean_return if feasible else s.mean_unsafe, i)

    return min(range(len(scores)), key=key)
