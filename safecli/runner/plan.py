"""The one front door of training: what a training command (`safecli run`, `sweep-theta`,
…) or `safecli.api.train` was asked, checked by the same rules and expanded into run
specs before anything is written.

Bad input raises `validation.BadInput` (a ValueError; the CLI prints it as one line and
exits 2), an unknown domain `UnknownDomainError` (a KeyError, likewise one line).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from safecli import validation
from safecli.config import RunSpec


@dataclass(frozen=True)
class TrainingPlan:
    """Every run spec to train, the seeds asked for, the store and its results folder."""

    specs: list[RunSpec]
    n_seeds: int | None  # seeds 0..N-1 (None: the config's count)
    seed_values: list[int] | None  # exactly these seeds
    db_url: str
    results_dir: Path
    notes: list[str] = field(default_factory=list)  # pairs left out, for the caller to show


def plan_training(
    *,
    envs: Sequence[str] | None,
    algos: Sequence[str] | None,
    thetas: Sequence[float] | None,
    seeds: int | None,
    seed_values: Sequence[int] | None,
    jobs: int,
    preset: str,
    db: str | None,
    config: Path | None,
    sets: list[str] | None = None,
    env_option: str = "--env",
    default_algos: list[str] | None = None,
    default_thetas: list[float] | None = None,
) -> TrainingPlan:
    """Check everything a training call was given (nothing is written before) and expand
    the cells. An empty or ``all`` domain list means the paper's domains that exist; an
    empty algorithm list ``default_algos`` (else all); ``all`` skips impossible pairs."""
    from safecli.config import default_config_path, expand_runs, load_experiments
    from safecli.store.paths import results_dir_for

    given = validation.check_training_inputs(
        envs=envs,
        algos=algos,
        thetas_=thetas,
        seeds=seeds,
        seed_list=seed_values,
        jobs=jobs,
        db=db,
        env_option=env_option,
    )
    exp = load_experiments(config or default_config_path(), sets)
    domains = resolve_envs(given.envs)
    notes: list[str] = []
    pairs = resolve_algos(given.algos or default_algos or [], domains, notes)
    cell_thetas = given.thetas or default_thetas
    specs = [s for a, on in pairs for s in expand_runs(exp, on, [a], preset, cell_thetas)]
    if not specs:
        raise validation.BadInput("nothing to run for that choice of domains and algorithms")
    results_dir = validation.writable_dir(results_dir_for(given.db_url), "results folder")
    return TrainingPlan(specs, given.seeds, given.seed_values, given.db_url, results_dir, notes)


def resolve_envs(names: list[str]) -> list[str]:
    from safecli.domains.registry import available_domains, get_domain

    if not names or names == ["all"]:
        # "all" means the paper's domains that exist; the slow third-party one is opt-in.
        return [d for d in available_domains() if d != "highway"]
    for n in names:
        get_domain(n)  # UnknownDomainError names the known ones
        if n not in available_domains():
            raise validation.BadInput(f"domain {n!r} is not available in this install")
    return names


def resolve_algos(
    names: list[str], envs: list[str], notes: list[str]
) -> list[tuple[str, list[str]]]:
    """Each algorithm with the domains it runs on; a named one left out of some domains
    says so in ``notes``, one that runs on none of them is bad input. A group name alone
    (``all``: the paper's algorithms; ``benchmark``, ``every``) is each of its algorithms
    where it can run, silently."""
    from safecli.algorithms import ALGO_GROUPS, ALGORITHMS, algorithms_in_group
    from safecli.domains.registry import get_domain

    def possible(algo: str, env: str) -> bool:
        return ALGORITHMS[algo].applies_to(env, get_domain(env).has_model)

    names = names or ["all"]
    if len(names) == 1 and names[0] in ALGO_GROUPS:
        chosen = algorithms_in_group(names[0])
        return [(a, ok) for a in chosen if (ok := [e for e in envs if possible(a, e)])]
    out = []
    for a in names:
        if a not in ALGORITHMS:
            groups = ", ".join(ALGO_GROUPS)
            known = ", ".join(ALGORITHMS)
            raise validation.BadInput(f"unknown algorithm {a!r} (known: {known}; groups: {groups})")
        ok = [e for e in envs if possible(a, e)]
        if not ok:
            raise validation.BadInput(f"algorithm {a!r} cannot run on {', '.join(envs)}")
        if len(ok) < len(envs):
            notes.append(f"{a} skipped on {', '.join(e for e in envs if e not in ok)} (no model)")
        out.append((a, ok))
    return out
