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


ANOTHER_THREAD = """
import signal, sys, threading, time
from sonrt_tools.signals import stop_on_signals
stop = threading.Event()
stop_on_signals(stop)
main = threading.main_thread()

def main_blocked_in_the_wait():
    frame = sys._current_frames()[main.ident]
    with open(f"/proc/self/task/{main.native_id}/stat") as stat:
        sleeping = stat.read().rsplit(")", 1)[1].split()[0] == "S"
    return frame.f_code.co_name == "wait" and frame.f_back.f_code.co_name == "wait" and sleeping

def take_the_signal():
    while not main_blocked_in_the_wait():
        time.sleep(0.01)
    # The kernel may hand a process's signal to any of its threads; this one takes it.
    signal.pthread_kill(threading.get_ident(), signal.SIGTERM)

threading.Thread(target=take_the_signal).start()
stop.wait()
print("stopped", flush=True)
"""


def test_a_signal_taken_by_another_thread_ends_the_main_threads_wait():
    # Python runs handlers only on the main thread, which blocked in the wait never woke to run this one (a
    # sorter outlived its killed launcher so, 4 runs of 105 under load).
    waiter = subprocess.run([sys.executable, "-c", ANOTHER_THREAD], capture_output=True, text=True, timeout=10)
    assert (waiter.returncode, waiter.stdout) == (0, "stopped\n")
