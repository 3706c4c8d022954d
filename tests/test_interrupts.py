"""An interrupt that lands in a finaliser (a weakref callback of a collected object) is
not printed as an ignored traceback and lost: it reaches the main thread, which stops."""

from __future__ import annotations

import subprocess
import sys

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
