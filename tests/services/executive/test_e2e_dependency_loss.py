"""A service that disappears mid-job, on the whole cell as real processes: perception runs on its own
(`sonrt run perception`) beside `sonrt up` of the rest, so the test can stop and restart it alone."""

from __future__ import annotations

import threading

import httpx
import pytest

from schemas.executive import JobEvent
from sonrt.bus import ServiceNode, open_session, wait_for_services
from tests.conftest import Launched, free_tcp_endpoint
from tests.services.executive.test_e2e import HARD_CASE, TARGET, Cell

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
    endpoint = free_tcp_endpoint()
    port = int(free_tcp_endpoint().rsplit(":", 1)[1])
    env = {
        "SONRT_CELL": CELL,
        "SONRT_API_PORT": str(port),
        "SONRT_EXECUTIVE_DB": str(tmp_path_factory.mktemp("executive") / "jobs.sqlite3"),
        "SONRT_DEPENDENCY_TIMEOUT_S": str(DEPENDENCY_TIMEOUT_S),
    }
    launched = Launched(["up", "sim_arm", "sorter", "motion", "executive", "--listen", endpoint], env=env)
    try:
        launched.expect(r"all services up", timeout_s=300)
        node = ServiceNode("e2e", session=open_session(connect=[endpoint]), cell=CELL)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as api:
            split = SplitCell(api, node, endpoint, env)
            split.start_perception()
            yield split
            split.stop_perception()
        node.close()
    finally:
        launched.stop()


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
