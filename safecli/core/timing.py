"""Where a job's wall time goes: the training loop and the evaluations, tallied per process.

The training loop (`SeedBatchTrainer.train`, without its checkpoint callbacks) and every
batched evaluation (`runner.evaluation.evaluate`) add their wall seconds and their work
here; a job reads the tallies before and after it runs (`since`) and stores the
difference with its runs, so `run --dry-run` can learn this machine's per-step rates and
its fixed costs apart (safecli.runner.estimate). Jobs of one process run one at a time,
so the difference is the job's own.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class Tally:
    train_seconds: float = 0.0
    train_steps: int = 0  # env steps of the stack (all its seeds step together)
    eval_seconds: float = 0.0
    eval_calls: int = 0
    eval_episodes: int = 0
    eval_loop_steps: int = 0  # simulator steps of the batched evaluations
    eval_episode_steps: int = 0  # episode steps over all evaluated episodes

    def since(self, before: Tally) -> dict[str, float]:
        now, then = asdict(self), asdict(before)
        return {k: now[k] - then[k] for k in now}


TOTALS = Tally()


def snapshot() -> Tally:
    return Tally(**asdict(TOTALS))
