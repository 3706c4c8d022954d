"""Stopping on Ctrl-C and SIGTERM alike.

SIGTERM (a scheduler's cancel, ``kill``) is turned into `Terminated`, a `KeyboardInterrupt`,
so both take the same path: workers stop, runs are released, and the command says how to
resume. The exit code follows the shell's convention (130 for SIGINT, 143 for SIGTERM).
"""

from __future__ import annotations

import _thread
import signal
import sys
import threading


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived."""

    exit_code = 143


def _raise_terminated(_signum, _frame) -> None:
    raise Terminated()


def install_sigterm_handler() -> None:
    """In the main thread only (Python's rule for signal handlers); elsewhere a no-op.

    Also: an interrupt that lands inside a finaliser or weakref callback (a garbage-
    collected SQLAlchemy object, say) cannot propagate, so Python would print it as an
    "Exception ignored … Traceback" and drop it. Such an interrupt is handed back to the
    main thread instead, where the command stops the usual way."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)
        previous = sys.unraisablehook

        def redeliver(unraisable) -> None:
            if isinstance(unraisable.exc_value, KeyboardInterrupt):
                code = getattr(unraisable.exc_value, "exit_code", None)
                sig = signal.SIGTERM if code == 143 else signal.SIGINT
                # From another thread, a moment later: after this callback has returned.
                threading.Timer(0.05, _thread.interrupt_main, args=(sig,)).start()
                return
            previous(unraisable)

        sys.unraisablehook = redeliver


def exit_code(e: KeyboardInterrupt) -> int:
    return getattr(e, "exit_code", 130)
