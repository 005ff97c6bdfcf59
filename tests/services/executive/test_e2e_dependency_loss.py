"""A service that disappears mid-job, on the whole cell as real processes: perception runs on its own
(`sonrt run perception`) beside `sonrt up` of the rest, so the test can stop and restart it alone."""

from __future__ import annotations

import threading

import pytest

from schemas.executive import JobEvent
from sonrt.bus import wait_for_services
from tests.cell import HARD_CASE, TARGET, Cell, cell_over_rest
from tests.conftest import Launched

pytestmark = pytest.mark.e2e

CELL = "e2edeps"
DEPENDENCY_TIMEOUT_S = 15


class SplitCell(Cell):
    def __init__(self, api, node, endpoint, env):
        super().__init__(api, node)
        self.keys = node.keys
        self.env = dict(env, SONRT_ZENOH_CONNECT=endpoint)
        self.perception: Launched | None = None

    def start_perception(self) -> None:
        self.perception = Launched(["run", "perception"], env=self.env)
        assert wait_for_services(self.node.session, self.keys, {"perception"}, timeout_s=120) == set()

    def stop_perception(self) -> None:
        self.perception.stop()


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    services = ["sim_arm", "sorter", "motion", "executive"]  # perception runs on its own, below
    with cell_over_rest(tmp_path_factory, CELL, services, DEPENDENCY_TIMEOUT_S, make=SplitCell) as split:
        split.start_perception()
        try:
            yield split
        finally:
            split.stop_perception()


def test_perception_lost_mid_job_pauses_and_the_job_resumes_when_it_is_back(cell):
    cell.reset(layout=HARD_CASE)
    paused = threading.Event()

    def on_event(event: JobEvent) -> None:
        if event.kind == "move" and event.move.index == 0:
            cell.stop_perception()
        if event.to_phase == "paused":
            paused.set()
            threading.Thread(target=cell.start_perception, daemon=True).start()

    job = cell.sort(on_event=on_event)
    assert paused.is_set()
    assert job.state == "succeeded", job.error
    assert cell.truth() == TARGET
    assert cell.api.get("/health").json()["ok"] is True


def test_perception_that_stays_away_fails_the_job_with_a_clear_reason_in_bounded_time(cell):
    cell.reset(layout=HARD_CASE)
    events: list[JobEvent] = []

    def on_event(event: JobEvent) -> None:
        events.append(event)
        if event.kind == "move" and event.move.index == 0:
            cell.stop_perception()

    job = cell.sort(on_event=on_event)
    assert job.state == "failed"
    assert f"perception did not come back within {DEPENDENCY_TIMEOUT_S} s" in job.error
    paused_at = next(e.time for e in events if e.to_phase == "paused")
    assert job.finished_at - paused_at < DEPENDENCY_TIMEOUT_S + 5
    health = cell.api.get("/health").json()
    assert health["alive"]["perception"] is False and health["ok"] is False
    cell.start_perception()  # leave the cell whole
