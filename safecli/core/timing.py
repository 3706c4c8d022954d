"""Where a job's time goes: the training loop and the evaluations, tallied per process.

The training loop (`SeedBatchTrainer.train`, without its checkpoint callbacks) and every
batched evaluation (`runner.evaluation.evaluate`) add their seconds and their work here;
a job reads the tallies before and after it runs (`since`) and stores the difference with
its runs, so `run --dry-run` can learn this machine's per-step rates and its fixed costs
apart (safecli.runner.estimate). Jobs of one process run one at a time, so the difference
is the job's own.

Each part is timed on two clocks: the wall clock, and this process's CPU clock. A job
that shared its core with other work takes longer on the first but about as long on the
second, so the CPU seconds are what the job costs on a machine it has to itself (a job
computes on one thread).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass


def now() -> tuple[float, float]:
    """(wall, CPU) seconds, to subtract: `elapsed(now())` later."""
    return time.perf_counter(), time.process_time()


def elapsed(start: tuple[float, float]) -> tuple[float, float]:
    """(wall, CPU) seconds since ``start``."""
    wall, cpu = now()
    return wall - start[0], cpu - start[1]


@dataclass
class Tally:
    train_seconds: float = 0.0
    train_cpu_seconds: float = 0.0
    train_steps: int = 0  # env steps of the stack (all its seeds step together)
    eval_seconds: float = 0.0
    eval_cpu_seconds: float = 0.0
    eval_calls: int = 0
    eval_episodes: int = 0
    eval_loop_steps: int = 0  # simulator steps of the batched evaluations
    eval_episode_steps: int = 0  # episode steps over all evaluated episodes

    def add_train(self, spent: tuple[float, float], steps: int) -> None:
        self.train_seconds += spent[0]
        self.train_cpu_seconds += spent[1]
        self.train_steps += steps

    def add_eval(self, spent: tuple[float, float]) -> None:
        self.eval_seconds += spent[0]
        self.eval_cpu_seconds += spent[1]

    def since(self, before: Tally) -> dict[str, float]:
        now, then = asdict(self), asdict(before)
        return {k: now[k] - then[k] for k in now}


TOTALS = Tally()


def snapshot() -> Tally:
    return Tally(**asdict(TOTALS))
