"""SIGINT and SIGTERM as a request to stop, taken safely in a threaded process.

Two ways this went wrong, both seen as a sorter that outlived its killed launcher (`sonrt up`'s children
get SIGTERM when it dies, once for each of its threads that the kernel reparents them to):
- A handler that calls `threading.Event.set()` can deadlock the main thread: `set()` takes the Event's
  lock, and a second signal that lands while the first handler holds it runs the handler again on the same
  thread, which then waits forever for a lock it holds itself.
- Python runs a signal's handler only on the main thread, between bytecodes. When the kernel hands the
  signal to another thread (one of Zenoh's), the main thread, blocked in `stop.wait()`, is never woken to
  run it (py-spy, 2026-12-25: 4 runs of 105 under load hung, the handler never ran, the stop thread still waiting).

So nothing here depends on the main thread running: CPython's C-level handler writes the signal's number
to the wakeup fd on whichever thread receives it, and a thread of its own, blocked reading that pipe,
sets the Event. The Python handler writes to the same pipe too, in case something else takes the wakeup
fd over (there is one per process).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading


def stop_on_signals(stop: threading.Event) -> None:
    """Set `stop` when SIGINT or SIGTERM arrives (call from the main thread, as `signal.signal` requires)."""
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)  # a full pipe drops a byte rather than block a handler
    signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)

    def on_signal(signum: int, _frame) -> None:
        with contextlib.suppress(BlockingIOError):  # full: a stop is asked already
            os.write(write_end, bytes([signum]))

    def pass_on() -> None:
        os.read(read_end, 1)
        stop.set()  # set once: later signals only ask again for what is already asked

    threading.Thread(target=pass_on, name="stop-signal", daemon=True).start()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
