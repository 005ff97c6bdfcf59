"""`sonrt up`'s restart policy, as pure logic: deaths and a clock in, a back-off or a refusal out."""

from __future__ import annotations

import pytest

from schemas.settings import LauncherSettings
from sonrt_tools.launcher import MAX_BACKOFF_S, RestartPolicy, write_line


def policy(**settings) -> RestartPolicy:
    return RestartPolicy(LauncherSettings.model_construct(**settings))  # the defaults, with `settings` on top


def test_a_dead_service_is_restarted_after_a_back_off_that_doubles():
    restarts = policy(max_restarts=5, restart_window_s=60, restart_backoff_s=0.5)
    delays = [restarts.after_death("perception", now)[0] for now in (0.0, 1.0, 2.0, 3.0)]
    assert delays == [0.5, 1.0, 2.0, 4.0]


def test_the_back_off_is_capped():
    restarts = policy(max_restarts=10, restart_window_s=600, restart_backoff_s=1.0)
    delays = [restarts.after_death("motion", float(now))[0] for now in range(6)]
    assert delays[-1] == MAX_BACKOFF_S and max(delays) == MAX_BACKOFF_S


def test_a_service_that_keeps_dying_stops_the_cell_and_says_why():
    restarts = policy(max_restarts=2, restart_window_s=60, restart_backoff_s=0.5)
    assert restarts.after_death("sorter", 0.0)[0] is not None
    assert restarts.after_death("sorter", 10.0)[0] is not None
    delay, why = restarts.after_death("sorter", 20.0)
    assert delay is None and why == "sorter died 3 times within 60 s: stopping the cell"


def test_deaths_older_than_the_window_are_forgotten_and_services_are_counted_apart():
    restarts = policy(max_restarts=1, restart_window_s=60, restart_backoff_s=0.5)
    assert restarts.after_death("sorter", 0.0)[0] == 0.5
    assert restarts.after_death("recorder", 1.0)[0] == 0.5  # another service: its own count
    assert restarts.after_death("sorter", 61.0)[0] == 0.5  # the first death is out of the window


def test_the_simulator_is_not_restarted():
    delay, why = policy().after_death("sim_arm", 0.0)
    assert delay is None and "new world" in why


@pytest.mark.parametrize("name", ["perception", "sorter", "motion", "executive", "recorder"])
def test_every_client_of_the_simulator_is_restarted(name):
    assert policy().after_death(name, 0.0)[0] == pytest.approx(0.5)


class _Writes:
    """A stream that keeps each write apart (a pipe written through, as sys.stderr is)."""

    def __init__(self):
        self.writes: list[str] = []

    def write(self, text: str) -> int:
        self.writes.append(text)
        return len(text)

    def flush(self) -> None:
        pass


def test_a_line_and_its_newline_go_in_one_write():
    # Two writes let another thread's line in between when stdout and stderr share a pipe (`sonrt up 2>&1`):
    # "[sorter] ... ready for cell(s) pipetestsorter      up (pid 15039, 1.3 s)" in a test, once in 40 under load.
    stream = _Writes()
    write_line(stream, "[sorter] ready")
    assert stream.writes == ["[sorter] ready\n"]
