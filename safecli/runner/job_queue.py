"""The order in which a plan's jobs may start: at once, except where one job reuses
another's Two-DQN stage 1 (the local pool and the Ray executor both draw from it)."""

from __future__ import annotations

from safecli.algorithms import staged_algorithms
from safecli.runner.job import Job
from safecli.runner.stage1 import stage1_key, stage1_path


def stage1_leaders(jobs: list[Job]) -> dict[int, int]:
    """Index of each job that reuses another job's Two-DQN stage 1 → index of that job.

    Stage 1 does not read θ, so the first job of each stage-1 key (Two-DQN at one θ, or
    the deploy-only shield) trains it and saves it; the others of the key start at stage 2
    from that file instead of training it again.
    """
    leaders: dict[int, int] = {}
    first_of: dict[str, int] = {}
    for i, job in enumerate(jobs):
        if job.spec.algo in staged_algorithms():  # Two-DQN and the deploy shield share it
            key = stage1_key(job.spec, list(job.seeds))
            if key in first_of:
                leaders[i] = first_of[key]
            else:
                first_of[key] = i
    return leaders


class JobQueue:
    """The plan's jobs in order, each released as soon as it may start.

    A job that reuses another's stage 1 waits until that stage-1 file is on disk (saved at
    the end of the leader's stage 1, long before the leader ends) or until the leader has
    ended (if it failed, the follower trains stage 1 itself). Everything else is ready at
    once, so a free worker never idles while some job could run: a barrier between "first
    jobs of each stage 1" and "the rest" kept one core idle for the length of the longest
    first job.
    """

    def __init__(self, jobs: list[Job]):
        self.jobs = list(jobs)
        self._leader = stage1_leaders(self.jobs)
        self._pending = list(range(len(self.jobs)))
        self._ended: set[int] = set()

    def __bool__(self) -> bool:
        return bool(self._pending)

    def _ready(self, i: int) -> bool:
        leader = self._leader.get(i)
        if leader is None or leader in self._ended:
            return True
        job = self.jobs[i]
        return stage1_path(job.results_dir, job.spec, list(job.seeds)).exists()

    def pop_ready(self) -> tuple[int, Job] | None:
        """The first pending job that may start now (its index and itself), or None."""
        for i in self._pending:
            if self._ready(i):
                self._pending.remove(i)
                return i, self.jobs[i]
        return None

    def ended(self, i: int) -> None:
        self._ended.add(i)
