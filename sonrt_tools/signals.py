"""SIGINT and SIGTERM as a request to stop, taken safely.

A handler that calls `threading.Event.set()` can deadlock the main thread: `set()` takes the Event's lock,
and a second signal that lands while the first handler holds it runs the handler again on the same
thread, which then waits forever for a lock it holds itself. A sorter outlived its killed launcher this
way (`sonrt up`'s children get SIGTERM when it dies, and may get more than one). The handler here only
puts on a `queue.SimpleQueue`, whose `put` the Python docs state is reentrant; a thread of its own
passes the request on to the Event.
"""

from __future__ import annotations

import queue
import signal
import threading


def stop_on_signals(stop: threading.Event) -> None:
    """Set `stop` when SIGINT or SIGTERM arrives (call from the main thread, as `signal.signal` requires)."""
    arrived: queue.SimpleQueue[int] = queue.SimpleQueue()

    def on_signal(signum: int, _frame) -> None:
        arrived.put(signum)

    def pass_on() -> None:
        arrived.get()
        stop.set()  # set once: later signals only ask again for what is already asked

    threading.Thread(target=pass_on, name="stop-signal", daemon=True).start()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
