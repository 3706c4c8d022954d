"""Stopping on Ctrl-C and SIGTERM alike.

SIGTERM (a scheduler's cancel, ``kill``) is turned into `Terminated`, a `KeyboardInterrupt`,
so both take the same path: workers stop, runs are released, and the command says how to
resume. The exit code follows the shell's convention (130 for SIGINT, 143 for SIGTERM).
"""

from __future__ import annotations

import signal
import threading


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived."""

    exit_code = 143


def _raise_terminated(_signum, _frame) -> None:
    raise Terminated()


def install_sigterm_handler() -> None:
    """In the main thread only (Python's rule for signal handlers); elsewhere a no-op."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)


def exit_code(e: KeyboardInterrupt) -> int:
    return getattr(e, "exit_code", 130)
