"""The names a run leaves behind: the phases of its metric rows and the files of its
results folder.

The runner writes them; the store (``runs rm``), the reports and the API read them back.
Defined here, below all of them, so no reader has to ask the writer how it spelled a name.
Where the results folder itself is (``x.db`` → ``x.results/``) is the store's rule
(`safecli.store.paths`); what lies inside it is this module's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

# ---- phases of a metrics row -------------------------------------------------------------

ROLLOUT = "rollout"  # the real exploration episodes finished since the previous checkpoint
TRAIN = "train"  # a frozen-weights evaluation at a checkpoint (paper Figs. 3–4)
FINAL = "final"  # the final evaluation (paper Table 1)
PHASES = (ROLLOUT, TRAIN, FINAL)

# Which of a run's networks is deployed: the last iterate, or (``deploy_best``) the
# checkpoint whose frozen-policy evaluation scored best.
LAST, BEST = "last", "best"
NETWORKS = (LAST, BEST)
# Which rule masks it: the paper's (argmax Q over P_safe ≥ θ), or the preset's
# ``deploy_rule`` at ``deploy_theta``.
PAPER, DEPLOY = "paper", "deploy"
RULES = (PAPER, DEPLOY)

FINAL_BEST = "final_best"
FINAL_RULE = "final_rule"
FINAL_BEST_RULE = "final_best_rule"


@dataclass(frozen=True)
class FinalEvaluation:
    """One final evaluation of a run: which network under which rule, always on the
    ``final`` phase's episodes so that all of them are paired. Stored as a metrics row
    whose phase names the pair (the names committed databases already hold)."""

    network: str = LAST
    rule: str = PAPER

    def __post_init__(self) -> None:
        if self.network not in NETWORKS or self.rule not in RULES:
            raise ValueError(f"no final evaluation ({self.network!r}, {self.rule!r})")

    @property
    def phase(self) -> str:
        return _FINAL_PHASE[self.network, self.rule]


_FINAL_PHASE = {
    (LAST, PAPER): FINAL,
    (BEST, PAPER): FINAL_BEST,
    (LAST, DEPLOY): FINAL_RULE,
    (BEST, DEPLOY): FINAL_BEST_RULE,
}
FINAL_PHASES = tuple(_FINAL_PHASE.values())

# ---- the results folder --------------------------------------------------------------

RESULTS_SUFFIX = ".results"  # DIR/x.db keeps its files in DIR/x.results/
POLICIES = "policies"  # kept policies, one file per run (and network)
CHECKPOINTS = "checkpoints"  # resumable state, per (config, seed batch); gone when finished
STAGE1 = "stage1"  # Two-DQN's stage 1, shared by every θ
REPORTS = "reports"  # the default output of `safecli report`


def policy_path(results_dir: str | Path, run_id: int, network: str = LAST) -> Path:
    """The kept file of a run's last iterate, or (``best``) of its best checkpoint."""
    if network not in NETWORKS:
        raise ValueError(f"checkpoint must be one of {NETWORKS}, got {network!r}")
    suffix = "" if network == LAST else "-best"
    return Path(results_dir) / POLICIES / f"run-{int(run_id)}{suffix}.pt"


def checkpoint_path(results_dir: str | Path, config_hash: str, seeds: list[int]) -> Path:
    """The resumable state of one job: a configuration and the seeds trained together."""
    name = f"{config_hash}-seeds-{'-'.join(map(str, seeds))}.pt"
    return Path(results_dir) / CHECKPOINTS / name


def checkpoints_of(results_dir: str | Path, config_hash: str) -> dict[Path, set[int]]:
    """Every resumable state of a configuration on disk, with the seeds each one holds."""
    folder = Path(results_dir) / CHECKPOINTS
    return {
        path: {int(x) for x in path.stem.split("-seeds-")[1].split("-")}
        for path in folder.glob(f"{config_hash}-seeds-*.pt")
    }


def stage1_path(results_dir: str | Path, key: str) -> Path:
    """Two-DQN's saved stage 1 of one (domain, settings, seeds) key."""
    return Path(results_dir) / STAGE1 / f"{key}.pt"


def manifest_path(path: str | Path) -> Path:
    """The manifest beside kept file ``path``: ``run-7.pt`` → ``run-7.pt.json`` (whose
    file it is and its checksum; safecli.runner.policies)."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def legacy_file(path: Path, results_dir: str | Path) -> Path | None:
    """Where an older safecli kept ``path`` (a file under ``results_dir``): in the folder
    holding the database itself. Lets a run interrupted before the update resume."""
    results_dir = Path(results_dir)
    if not results_dir.name.endswith(RESULTS_SUFFIX):
        return None
    old = results_dir.parent / Path(path).relative_to(results_dir)
    return old if old.exists() else None
