"""sonrt_tools.signals: a stop request by signal that cannot deadlock the thread it lands on."""

from __future__ import annotations

import signal
import subprocess
import sys

from tests.sonrt_tools.test_launcher import signal_burst

WAITER = """
import threading
from sonrt_tools.signals import stop_on_signals
stop = threading.Event()
stop_on_signals(stop)
print("waiting", flush=True)
stop.wait()
"""


def test_a_burst_of_sigterm_always_ends_the_wait():
    # With the handler setting the Event itself, 6 of 30 such processes hung here.
    for _ in range(10):
        waiter = subprocess.Popen([sys.executable, "-c", WAITER], stdout=subprocess.PIPE, text=True)
        try:
            assert waiter.stdout.readline() == "waiting\n"
            signal_burst(waiter.pid)
            # ended, by its own return or by a late SIGTERM after Python gave the default handler back at exit
            assert waiter.wait(timeout=10) in (0, -signal.SIGTERM)
        finally:
            if waiter.poll() is None:
                waiter.kill()
                waiter.wait()
