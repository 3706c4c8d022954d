"""A local pool of worker processes, one process per job.

One process per job (rather than a `ProcessPoolExecutor`) so that:

* a worker the OS kills (an out-of-memory SIGKILL) fails only its own job — an executor
  pool would be "broken" and fail every queued job with it;
* an interrupt stops everything at once: queued jobs never start, running workers get
  SIGTERM (they release their runs and exit), and any that do not exit within
  ``STOP_GRACE_S`` are killed and their runs released here.

Workers ignore SIGINT: a terminal's Ctrl-C reaches the whole process group, and the parent
alone decides how to stop them, so no worker prints a traceback of its own. A worker is
started with SIGINT and SIGTERM deferred in the parent, and SIGINT blocked — inherited —
in the new process until it has set its handlers: an interrupt in the first seconds, while
workers are still starting, never kills one halfway through its start-up or lands before
the parent knows the process it must stop. Stopping is bounded: releasing the stopped
workers' runs waits at most ``RELEASE_WAIT_S`` for the store (else they go stale and
resume later).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import threading
import time
from multiprocessing.connection import wait

from safecli.core import numerics
from safecli.runner.interrupts import BLOCKED, interrupts_deferred, redeliver_swallowed_interrupts
from safecli.runner.job import Job, JobOutcome, run_job
from safecli.runner.job_queue import JobQueue
from safecli.store.engine import Store

STOP_GRACE_S = 5.0
RELEASE_WAIT_S = 5.0  # an interrupted command never waits longer on the store than this
WAITING_POLL_S = 2.0  # how often a pool with waiting jobs looks for their stage 1


def die_with_parent() -> None:
    """Pool workers end when the command that started them dies (even by SIGKILL), so a
    killed ``safecli run`` leaves no orphan training on; Linux only, a no-op elsewhere."""
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        try:
            pr_set_pdeathsig = 1
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
        except OSError:
            pass


def _worker(job: Job, conn) -> None:
    die_with_parent()
    numerics.apply()  # the parent's mode, from the environment it set (spawned: fresh MKL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # → KeyboardInterrupt
    redeliver_swallowed_interrupts()
    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, BLOCKED)  # started blocked: handlers set
        outcome = run_job(job)  # releases its runs on KeyboardInterrupt
    except KeyboardInterrupt:
        os._exit(130)
    conn.send(outcome)
    conn.close()


def _receive(conn) -> JobOutcome | None:
    """The worker's outcome; None when it died before sending one (the pipe at EOF)."""
    try:
        return conn.recv() if conn.poll() else None
    except (EOFError, OSError):
        return None


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        name = signal.Signals(-exitcode).name
        hint = " (killed by the OS: out of memory?)" if name == "SIGKILL" else ""
        return f"worker process died of {name}{hint}; its runs resume on the next run"
    return f"worker process exited with code {exitcode} before reporting"


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker now, before any worker. Launched lazily by
    the first `Process.start`, it would block SIGINT around its own start and then unblock
    it, inside the block that keeps SIGINT blocked while a worker starts: that worker would
    begin with SIGINT live, and a Ctrl-C during its interpreter start-up aborts it with a
    fatal error instead of stopping it cleanly."""
    from multiprocessing import resource_tracker

    with interrupts_deferred():
        resource_tracker.ensure_running()


def run_pool(jobs: list[Job], workers: int, engine: Store) -> list[JobOutcome]:
    """Run ``jobs`` with at most ``workers`` processes at a time; outcomes in finish order.

    A job that reuses another's stage 1 starts once that stage 1 is saved (`JobQueue`);
    until then a free worker takes the next job that is ready."""
    ctx = multiprocessing.get_context("spawn")
    _start_resource_tracker()
    queue = JobQueue(jobs)
    # sentinel → (index in the plan, job, process, conn)
    running: dict[int, tuple[int, Job, object, object]] = {}
    out: list[JobOutcome] = []
    try:
        while queue or running:
            while len(running) < workers and (item := queue.pop_ready()) is not None:
                index, job = item
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_worker, args=(job, send), daemon=True)
                with interrupts_deferred():  # taken after, with the worker on the list
                    proc.start()
                    send.close()
                    running[proc.sentinel] = (index, job, proc, recv)
            # Wake now and then while jobs wait on a stage 1 that is still training.
            for sentinel in wait(list(running), timeout=WAITING_POLL_S if queue else None):
                index, job, proc, recv = running.pop(sentinel)
                proc.join()
                outcome = _receive(recv)
                recv.close()
                queue.ended(index)
                out.append(outcome or JobOutcome(job.label, [], [], _death(proc.exitcode)))
    except KeyboardInterrupt:
        _stop([proc for _, _, proc, _ in running.values()], engine)
        raise
    return out


def _stop(procs, engine: Store) -> None:
    """SIGTERM each worker, wait a few seconds, SIGKILL the rest; release what they held."""
    for proc in procs:
        if proc.is_alive():
            os.kill(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE_S
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join()
    from safecli.store.runs import release_owned

    host = socket.gethostname()
    owners = [f"{host}:{proc.pid}" for proc in procs]

    def release() -> None:
        with contextlib.suppress(Exception):
            release_owned(engine, owners)

    # A store that is away or locked now is no reason to hang: the runs go stale and
    # resume later, so the release gets a few seconds and no more.
    releaser = threading.Thread(target=release, daemon=True)
    releaser.start()
    releaser.join(RELEASE_WAIT_S)
