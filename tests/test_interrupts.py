"""An interrupt that lands in a finaliser (a weakref callback of a collected object) is
not printed as an ignored traceback and lost: it reaches the main thread, which stops."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import REPO

# Ctrl-C must be live in the child: a shell's background job (`cmd &`) starts with SIGINT
# ignored, and Python then installs no KeyboardInterrupt handler, so the interrupt handed
# back to the main thread would be dropped for a reason that has nothing to do with it.
SNIPPET = """
import signal, time, weakref
signal.signal(signal.SIGINT, signal.default_int_handler)
from safecli.runner.interrupts import install_sigterm_handler
install_sigterm_handler()
class A: pass
a = A()
def callback(ref): raise KeyboardInterrupt()
keep = weakref.ref(a, callback)
try:
    del a  # the callback runs here and its interrupt cannot propagate from it
    t = time.time()
    while time.time() - t < 5: pass
    print("lost")
except KeyboardInterrupt:
    print("delivered")
"""


def test_interrupt_inside_a_finaliser_reaches_the_main_thread():
    res = subprocess.run(
        [sys.executable, "-c", SNIPPET], capture_output=True, text=True, cwd=REPO, timeout=60
    )
    assert res.stdout.strip() == "delivered", res.stderr
    assert "Traceback" not in res.stderr


# A pool worker ignores SIGINT (the command's own handler stops it) and turns SIGTERM into
# a KeyboardInterrupt; one that lands in a finaliser there must stop the worker just the
# same, without printing a traceback onto the command's stderr, which the worker shares.
WORKER_SNIPPET = SNIPPET.replace(
    "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
    "from safecli.runner.interrupts import install_sigterm_handler\n"
    "install_sigterm_handler()",
    "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
    "signal.signal(signal.SIGTERM, signal.default_int_handler)\n"
    "from safecli.runner.interrupts import redeliver_swallowed_interrupts\n"
    "redeliver_swallowed_interrupts()",
)


def test_interrupt_inside_a_worker_finaliser_stops_the_worker():
    assert "SIG_IGN" in WORKER_SNIPPET
    res = subprocess.run(
        [sys.executable, "-c", WORKER_SNIPPET], capture_output=True, text=True, cwd=REPO, timeout=60
    )
    assert res.stdout.strip() == "delivered", res.stderr
    assert "Traceback" not in res.stderr


# ---- Ctrl-C while `--jobs 2` is still starting its worker processes ------------------------
def _children(pid: int) -> list[int]:
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
        found = []
        for tid in tasks:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                found += [int(c) for c in f.read().split()]
        return found
    except OSError:
        return []


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="reads /proc (Linux)")
def test_ctrl_c_while_worker_processes_start_stops_everything_within_seconds(tmp_path):
    from tests.conftest import TINY_TOML

    (tmp_path / "experiments.toml").write_text(TINY_TOML)
    argv = [sys.executable, "-m", "safecli.cli", "run", "--env", "continuum", "--algo",
            "dqn,two-dqn", "--preset", "tiny", "--seeds", "2", "--jobs", "2", "-q",
            "--config", str(tmp_path / "experiments.toml"),
            "--db", f"sqlite:///{tmp_path / 'r.db'}"]  # fmt: skip
    proc = subprocess.Popen(
        argv, cwd=REPO, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not _children(proc.pid) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None and _children(proc.pid), "no worker process started"
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the whole process group
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=60)
        stopped_in = time.monotonic() - t0
        for _ in range(100):  # and no worker outlives the command
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            pytest.fail("a worker process outlived the interrupted command")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert stopped_in < 20, stopped_in
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


# The first worker of a command also starts multiprocessing's resource tracker, whose launch
# blocks SIGINT around itself and then unblocks it. Inside the block that keeps SIGINT
# blocked while a worker starts, that left the first worker starting with SIGINT live: a
# Ctrl-C during its interpreter's start-up aborted it ("Fatal Python error:
# init_import_site"). The pool starts the tracker first; a worker then begins blocked.
# The "lazily" case shows the hole itself (Python 3.11's tracker): should a Python stop
# unblocking SIGINT there, it fails, and the workaround in `pool` can go.
TRACKER_SNIPPET = """
import multiprocessing, signal, sys
from safecli.runner import pool
from safecli.runner.interrupts import interrupts_deferred

def report(conn):
    conn.send(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set()))

if __name__ == "__main__":
    if sys.argv[1] == "pool":
        pool._start_resource_tracker()
    ctx = multiprocessing.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=report, args=(send,))
    with interrupts_deferred():
        proc.start()
    print("blocked" if recv.recv() else "live")
    proc.join()
"""


@pytest.mark.parametrize("start, expected", [("pool", "blocked"), ("lazily", "live")])
def test_the_first_worker_starts_with_sigint_blocked_once_the_tracker_runs(
    start, expected, tmp_path
):
    script = tmp_path / "first_worker.py"
    script.write_text(TRACKER_SNIPPET)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run(
        [sys.executable, str(script), start], capture_output=True, text=True, env=env,
        timeout=120,
    )  # fmt: skip
    assert res.stdout.strip() == expected, res.stderr
