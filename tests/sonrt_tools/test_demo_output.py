"""What `sonrt demo` lets through to the terminal, without a cell: the launcher's status lines only when
they bring bad news, the services' log lines only at WARNING and above (with a traceback that follows),
everything with --verbose; the log file followed as it grows."""

from __future__ import annotations

import io

import pytest

from sonrt_tools.cli import build_parser
from sonrt_tools.demo import LauncherEcho, LogFilter, LogFollower

LAUNCHER_LINES = {
    "sonrt: router on tcp/127.0.0.1:7447 (open, loopback), cell cell1, starting sim_arm, perception": False,
    "sim_arm     up (pid 4242, 1.3 s)": False,
    "sonrt: all services up; Ctrl-C stops the cell": False,
    "motion      DIED: exit status 1; last output: boom": True,
    "motion      restarting motion in 0.5 s (restart 1 of at most 5 within 60 s)": True,
    "motion      up again (pid 4343, restart 1, 1.1 s)": True,
    "perception  FAILED: no liveliness token within 300 s": True,
    "sonrt: stopping": False,
    "sonrt: stopped": False,
}
INFO = "[executive] 2026-12-17 00:24:11,684 executive INFO sonrt.executive: REST API on http://127.0.0.1:8080"
WARNING = "[executive] 2026-12-17 00:24:25,664 executive WARNING sonrt.bus: sorter's liveliness token is gone"
ERROR = "[motion] 2026-12-17 00:24:26,001 motion ERROR sonrt.bus: sonrt/cell1/motion/execute: handler failed"
TRACEBACK = [
    "[motion] Traceback (most recent call last):",
    '[motion]   File "x.py", line 1, in f',
    "[motion] ValueError: no",
]
LOG = [INFO, WARNING, ERROR, *TRACEBACK, INFO, "[sim_arm] an INFO record's continuation", WARNING]
SHOWN = [WARNING, ERROR, *TRACEBACK, WARNING]


@pytest.mark.parametrize("verbose", [False, True])
def test_the_launchers_lines_reach_the_terminal_only_with_bad_news_unless_verbose(verbose):
    out = io.StringIO()
    echo = LauncherEcho(out, verbose)
    for line, _bad_news in LAUNCHER_LINES.items():
        echo.write(line + "\n")
    shown = [line for line, bad_news in LAUNCHER_LINES.items() if verbose or bad_news]
    assert out.getvalue().splitlines() == shown


def test_only_warnings_and_errors_of_the_services_log_are_shown_with_their_tracebacks():
    quiet, verbose = LogFilter(verbose=False), LogFilter(verbose=True)
    assert [line for line in LOG if quiet.shown(line)] == SHOWN
    assert [line for line in LOG if verbose.shown(line)] == LOG


def test_the_log_file_is_followed_as_it_grows_and_read_to_the_stop(tmp_path):
    path = tmp_path / "cell.log"
    path.write_text(INFO + "\n")
    out = io.StringIO()
    follower = LogFollower(path, out, verbose=False).start()
    with open(path, "a") as log:
        log.write("\n".join(LOG[1:]) + "\n")
        log.write(WARNING[:30])  # a line still being written when the demo stops following
        log.flush()
        follower.stop()  # reads what was written before it
    assert out.getvalue().splitlines() == SHOWN


def test_demo_takes_verbose():
    parser = build_parser()
    assert parser.parse_args(["demo", "--verbose"]).verbose is True
    assert parser.parse_args(["demo", "--seed", "3"]).verbose is False
