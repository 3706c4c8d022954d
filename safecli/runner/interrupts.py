"""Stopping on Ctrl-C and SIGTERM alike.

SIGTERM (a scheduler's cancel, ``kill``) is turned into `Terminated`, a `KeyboardInterrupt`,
so both take the same path: workers stop, runs are released, and the command says how to
resume. The exit code follows the shell's convention (130 for SIGINT, 143 for SIGTERM).

`interrupts_deferred` holds both back over a few steps that must not be cut in half (a
worker process being started and put on the list of those to stop, an extension module
being imported — a KeyboardInterrupt inside pybind11's import code aborts the process),
then stops the command as usual.
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import sys
import threading

DEFERRED = (signal.SIGINT, signal.SIGTERM)
BLOCKED = {signal.SIGINT}  # what a process started while deferred inherits blocked


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived."""

    exit_code = 143


# Set once SIGTERM arrived: code that turns any exception raised in it into a plain
# KeyboardInterrupt (Ray's wait does) must not turn a SIGTERM's 143 into Ctrl-C's 130.
_terminated = threading.Event()


def _raise_terminated(_signum, _frame) -> None:
    _terminated.set()
    raise Terminated()


def install_sigterm_handler() -> None:
    """In the main thread only (Python's rule for signal handlers); elsewhere a no-op."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)
        redeliver_swallowed_interrupts()


def redeliver_swallowed_interrupts() -> None:
    """An interrupt that lands inside a finaliser or weakref callback (a garbage-collected
    SQLAlchemy object, say) cannot propagate, so Python would print it as an "Exception
    ignored … Traceback" and drop it. Such an interrupt is handed back to the main thread
    instead, where the process stops the usual way. Worker processes install it too: they
    share the command's stderr."""
    previous = sys.unraisablehook
    if getattr(previous, "_safecli_redeliver", False):
        return

    def redeliver(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            code = getattr(unraisable.exc_value, "exit_code", None)
            sig = signal.SIGTERM if code == 143 or _terminated.is_set() else signal.SIGINT
            if not callable(signal.getsignal(sig)):  # a worker ignores SIGINT
                sig = signal.SIGTERM
            # From another thread, a moment later: after this callback has returned.
            threading.Timer(0.05, _thread.interrupt_main, args=(sig,)).start()
            return
        previous(unraisable)

    redeliver._safecli_redeliver = True
    sys.unraisablehook = redeliver


def exit_code(e: KeyboardInterrupt) -> int:
    return 143 if _terminated.is_set() else getattr(e, "exit_code", 130)


@contextlib.contextmanager
def interrupts_deferred():
    """SIGINT and SIGTERM wait until the block ends, then take their usual course.

    The handlers record the signal instead of raising (another thread may receive it, and
    Python would raise in the main thread all the same); SIGINT is also blocked, so a
    process started meanwhile begins with it blocked (a worker unblocks it once it has
    set its own handlers). Outside the main thread: no effect (Python's rule)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived: list[int] = []
    handlers: dict = {}
    mask = None
    try:
        for sig in DEFERRED:
            handlers[sig] = signal.signal(sig, lambda n, _f: arrived.append(n))
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, BLOCKED)
        yield
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        if arrived:
            signal.raise_signal(arrived[0])  # now through the command's own handler
