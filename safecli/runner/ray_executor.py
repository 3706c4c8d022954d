"""Running jobs as Ray tasks (``safecli run --executor ray [--address ADDR]``).

Each task calls `run_job` on a Ray worker: the worker opens its own database engine from
the job's URL and writes its results straight to the store, so nothing but the small
`JobOutcome` travels back. Progress is read from the database, as with the local executor.

Choices made here:

* Without ``--address`` a private local Ray instance is started with
  ``$SAFECLI_RAY_NUM_CPUS`` CPUs (default: all of this machine's), no dashboard and no
  usage reporting, and shut down at the end. (Ray itself binds its services to the
  machine's primary address even when asked for 127.0.0.1; nothing is downloaded.)
  With an address, the command connects to that cluster and only disconnects at the end.
* An address is probed with a plain TCP connection first: Ray's own client retries an
  unreachable address forever, which would look like a hang.
* A task whose worker process dies (a SIGKILL, an out-of-memory kill) is retried by Ray
  up to ``TASK_RETRIES`` times. A retry is safe: the dead worker's runs count as
  interrupted (see `safecli.store.runs.is_interrupted`), so the retry claims them again and
  resumes from the last checkpoint; every write is an upsert on a natural key.
* Before any job is sent, every alive node must see the driver's results folder (see
  `safecli.runner.shared_results`); jobs carry it as an absolute path.
* Worker output is not forwarded to this terminal (it would tear the progress bars);
  errors come back as each job's outcome instead.
* Ctrl-C (or SIGTERM) stops the command within about a second and cancels its running
  tasks, killing their worker processes, also on a cluster; the runs they held are
  interrupted and the same command resumes them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import socket
import threading
import time
from typing import Any

from rich.console import Console

from safecli.config import ConfigError
from safecli.runner.executor import _with_progress
from safecli.runner.job import Job, JobOutcome, run_job
from safecli.runner.job_queue import JobQueue
from safecli.runner.pool import WAITING_POLL_S
from safecli.runner.shared_results import check_shared_results
from safecli.store.engine import Store

# Retries of a task whose worker process died; application errors are not retried
# (run_job records them on the runs and returns them).
TASK_RETRIES = 3
# ray.wait blocks in Ray's C++ core, where Python cannot raise KeyboardInterrupt: the
# driver waits in slices this long, so a Ctrl-C is acted on within about that time.
WAIT_SLICE_S = 0.5
CANCEL_WAIT_S = 10.0  # how long a cancelled task's worker may take to go


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--executor ray needs Ray: pip install -e '.[ray]' (or pip install 'ray>=2.30')"
        ) from None
    return ray


def _local_cpus() -> int:
    raw = os.environ.get("SAFECLI_RAY_NUM_CPUS")
    if raw is None:
        return os.cpu_count() or 1
    try:
        value = int(raw)
    except ValueError:
        raise ConfigError(f"SAFECLI_RAY_NUM_CPUS must be a whole number, got {raw!r}") from None
    if value < 1:
        raise ConfigError("SAFECLI_RAY_NUM_CPUS must be >= 1")
    return value


def probe_address(address: str, timeout_s: float = 5.0) -> None:
    """Raise `ConfigError` unless something listens at ``host:port`` (or ``ray://host:port``).

    Other forms (``auto``, ``local``) are left to Ray to resolve."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as e:
        raise ConfigError(f"cannot reach Ray at {address}: {e.strerror or e}") from None


def start_ray(address: str | None) -> Any:
    """Connect to the cluster at ``address`` or start a local instance; return the module."""
    # Read by Ray when it is imported. No usage reporting to Ray's servers unless the
    # user's environment asks for it; and Ray's C++ core would otherwise take over SIGTERM
    # in this driver, print a stack dump and abort: safecli's own handler stops the jobs
    # and exits 143, as without Ray.
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_DISABLE_FAILURE_SIGNAL_HANDLER", "1")
    ray = _import_ray()
    common = dict(log_to_driver=False, configure_logging=False, ignore_reinit_error=True)
    # ray.init replaces the SIGTERM handler with sys.exit(15); safecli's is put back.
    on_sigterm = signal.getsignal(signal.SIGTERM) if _main_thread() else None
    try:
        if address:
            probe_address(address)
            ray.init(address=address, **common)
        else:
            # "local": a private instance, never a cluster that `ray start` left running.
            ray.init(address="local", num_cpus=_local_cpus(), include_dashboard=False, **common)
    except ConfigError:
        raise
    except Exception as e:  # ConnectionError, TimeoutError, RuntimeError… all mean the same
        where = f"at {address}" if address else "locally"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"cannot start or reach Ray {where}: {first}") from None
    finally:
        if on_sigterm is not None:
            signal.signal(signal.SIGTERM, on_sigterm)
    return ray


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _remote_run_job(ray):
    # Defined here, not at import time, so that importing this module never needs Ray.
    return ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)(run_job)


def _error_text(e: BaseException) -> str:
    """One line for a failed task: the job's own error when there is one."""
    cause = getattr(e, "cause", None)
    if isinstance(cause, BaseException) and not isinstance(cause, type(e)):
        e = cause
    text = str(e).strip()
    first = text.splitlines()[0] if text else ""
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


def _cancel(ray, refs: list) -> None:
    """Stop running tasks: their worker processes are killed, so on a cluster nothing
    trains on after the command; the runs they held count as interrupted (their owner is
    gone) and the same command resumes them from their last checkpoint."""
    for ref in refs:
        # already finished, or Ray is going down: then there is nothing left to stop
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=True)
    # Wait for the cancellations to land while this driver still listens: Ray's core
    # logs a "Failed to push error to driver" line to the terminal for each that finds
    # the driver gone.
    with contextlib.suppress(Exception):
        ray.wait(refs, num_returns=len(refs), timeout=CANCEL_WAIT_S)


def run_ray(
    jobs: list[Job],
    *,
    address: str | None,
    engine: Store,
    console: Console | None = None,
    show_progress: bool = True,
) -> list[JobOutcome]:
    """Run every job as a Ray task; return their outcomes (a lost task is a failed job)."""
    ray = start_ray(address)
    try:
        folders = {j.results_dir: check_shared_results(ray, j.results_dir) for j in jobs}
    except BaseException:
        ray.shutdown()
        raise
    jobs = [dataclasses.replace(j, results_dir=str(folders[j.results_dir])) for j in jobs]

    def body() -> list[JobOutcome]:
        task = _remote_run_job(ray)
        queue = JobQueue(jobs)  # a job reusing another's stage 1 is sent once it is saved
        pending: dict[Any, tuple[int, Job]] = {}
        out: list[JobOutcome] = []
        try:
            while queue or pending:
                while (item := queue.pop_ready()) is not None:
                    pending[task.remote(item[1])] = item
                if not pending:  # only waiting jobs left, and nothing running to wait on
                    time.sleep(WAITING_POLL_S)
                    continue
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_SLICE_S)
                for ref in ready:
                    index, job = pending.pop(ref)
                    queue.ended(index)
                    try:
                        out.append(ray.get(ref))
                    except Exception as e:  # the task died for good, or Ray itself failed
                        out.append(JobOutcome(job.label, [], [], _error_text(e)))
        except BaseException:  # Ctrl-C, SIGTERM: stop the tasks too, not only this driver
            _cancel(ray, list(pending))
            raise
        return out

    try:
        return _with_progress(jobs, engine, console, show_progress, body)
    finally:
        ray.shutdown()
