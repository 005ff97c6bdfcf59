"""`sonrt demo`: the main job. Start the whole cell, put the books in a random layout, sort, print the result.

The layout comes from a seed (printed, so a run can be repeated with --seed); the sort is a real job
posted to the executive's REST API and followed live, as `sonrt sort` does.

The terminal shows the demo's own lines, the progress bar, the moves and the result; the services' logs
go to a file (its path printed once), and only their warnings and errors (and the launcher's news of a
service that failed or died) reach the terminal. `--verbose` shows everything.
"""

from __future__ import annotations

import re
import secrets
import sys
import threading
from pathlib import Path
from typing import TextIO

import httpx

from schemas.common import parse_shelf, shelf_text
from schemas.settings import SONRT_HOME
from schemas.sim import LayoutReply, SimReset
from sonrt.bus import RequestFailed, request
from sonrt_tools.client import ApiRefused, job, start
from sonrt_tools.commands.sort import follow, result_text
from sonrt_tools.harness import CellNotReady, started_cell

# a log record's first line, as sonrt_tools.runner formats it behind the launcher's "[service] " prefix
LOG_RECORD = re.compile(r"^\[[\w.-]+\] \d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ \S+ (?P<level>[A-Z]+) ")
SHOWN_LEVELS = frozenset({"WARNING", "ERROR", "CRITICAL"})
# the launcher's status lines that are news of trouble: a service that failed to start, died, was restarted or killed
LAUNCHER_TROUBLE = re.compile(r"FAILED|DIED|killed|refusing|did not stop|restarting|up again|stopping the cell")
FOLLOW_POLL_S = 0.2  # how often the log file is looked at for new lines


class LauncherEcho:
    """Where the launcher's status lines go: to `out` when `verbose`, else only those with bad news."""

    def __init__(self, out: TextIO, verbose: bool):
        self.out, self.verbose = out, verbose

    def write(self, text: str) -> int:
        for line in text.splitlines(keepends=True):
            if self.verbose or LAUNCHER_TROUBLE.search(line):
                self.out.write(line)
        return len(text)

    def flush(self) -> None:
        self.out.flush()


class LogFilter:
    """Which lines of the services' log reach the terminal: every one when `verbose`, else the records at
    WARNING and above with their continuation lines (a traceback)."""

    def __init__(self, verbose: bool):
        self.verbose, self._showing = verbose, False

    def shown(self, line: str) -> bool:
        record = LOG_RECORD.match(line)
        if record is not None:
            self._showing = record["level"] in SHOWN_LEVELS
        return self.verbose or self._showing


class LogFollower:
    """Follows a log file from its start on a thread, writing the lines `LogFilter` shows to `out`, until
    `stop()` (which writes what had arrived by then)."""

    def __init__(self, path: Path, out: TextIO, verbose: bool):
        self.path, self.out, self.filter = path, out, LogFilter(verbose)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="demo:log", daemon=True)

    def start(self) -> LogFollower:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        with open(self.path, errors="replace") as log:
            partial = ""
            while True:
                stopping = self._stop.is_set()  # read once more after the stop: what was written before it
                chunk = log.read()
                lines = (partial + chunk).split("\n")
                partial = lines.pop()  # a line still being written
                for line in lines:
                    if self.filter.shown(line):
                        self.out.write(line + "\n")
                self.out.flush()
                if stopping:
                    return
                self._stop.wait(FOLLOW_POLL_S)


def demo(seed: int | None, target: str | None, endpoint: str, out=sys.stdout, verbose: bool = False) -> int:
    """The whole cell on the user's own files and settings (`sonrt up` on `endpoint`), one sort, stopped."""
    seed = secrets.randbelow(10_000) if seed is None else seed
    body = {"target": parse_shelf(target)} if target else {}

    def say(line: str) -> None:
        print(line, file=out, flush=True)

    say(f"sonrt demo: seed {seed}; starting the cell on {endpoint}")
    follower: LogFollower | None = None
    try:
        with started_cell(SONRT_HOME / "demo", fresh=False, endpoint=endpoint, echo=LauncherEcho(out, verbose)) as cell:
            follower = LogFollower(cell.log, out, verbose).start()
            say(
                f"sonrt demo: the services' logs are in {cell.log}"
                + ("" if verbose else " (warnings and errors shown here; --verbose: all)")
            )
            session = cell.session()
            try:
                layout = request(session, cell.keys.sim_reset, SimReset(seed=seed), LayoutReply, timeout_s=30).layout
            finally:
                session.close()
            say(f"sonrt demo: books placed at random: {shelf_text(layout)}")
            with cell.api_client() as client:
                job_id = start(client, "/sort", body)
                follow(client, job_id, out)
                record = job(client, job_id)
            if not verbose:  # what the services say as the cell stops (peers gone) is no news
                follower.stop()
            say(result_text(record))
        say("sonrt demo: the cell is stopped")
        return 0 if record.state == "succeeded" else 1
    except ApiRefused as exc:
        say(f"sonrt demo: the executive refused the job: {exc}")
        return 1
    except (CellNotReady, RequestFailed, httpx.HTTPError) as exc:
        say(f"sonrt demo: {exc}")
        return 1
    finally:
        if follower is not None:
            follower.stop()
