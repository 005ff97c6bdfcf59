"""A fleet as a user starts it (`sonrt up --fleet --secure`): two cells on one router enforcing the fleet's
access control, one shared sorter, motion and recorder, and the fleet API; real processes, real physics,
driven through the fleet's REST API. Cell A has a Panda, cell B an FR3 (its cell.yaml's `robot`): the shared
motion plans each to its own arm's limits, and each sim_arm refuses samples beyond its own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import httpx
import pytest
from httpx_sse import connect_sse

from schemas import endpoints
from schemas.executive import TERMINAL_STATES, JobRecord
from schemas.fleet import CellList, FleetCell, FleetEvent
from schemas.motion import MotionPlanReply, MotionRequest
from schemas.sim import LayoutReply, SimReset, SimTruth, SimTruthRequest
from sonrt.bus import RequestFailed, request
from sonrt.config import load_cell_config
from sonrt_tools.client import api_client, recording
from sonrt_tools.harness import started_fleet
from tests.cell import cell_config_with
from tests.figures import FIGURES

pytestmark = pytest.mark.e2e

A, B = "fleeta", "fleetb"
LAYOUTS = {A: ["G", None, "B", "R", None, None], B: ["R", None, None, "G", None, "B"]}  # two moves each
TARGETS = {A: ["R", "G", "B", None, None, None], B: [None, None, None, "G", "B", "R"]}
WAIT_S = 240.0
LOST_WITHIN_S = 2.0
MOTION_PHASES = {"moving_to_pick", "grasping", "verifying_grasp", "moving_to_place", "placing"}


class Events:
    """The fleet API's SSE stream of every cell's events, read on a thread from before a test acts."""

    def __init__(self, client):
        self.received: list[FleetEvent] = []
        self.changed = threading.Condition()
        self._client = client
        self._connected = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        assert self._connected.wait(10), "the fleet's event stream did not open"

    def _read(self) -> None:
        try:
            with connect_sse(self._client, "GET", "/events", timeout=None) as source:
                source.response.raise_for_status()
                self._connected.set()
                for sse in source.iter_sse():
                    if sse.data:
                        with self.changed:
                            self.received.append(FleetEvent.model_validate_json(sse.data))
                            self.changed.notify_all()
        except httpx.HTTPError:  # the test closed its client, or the fleet stopped: the stream ends
            return

    def wait_for(self, condition, what: str, timeout_s: float = WAIT_S) -> None:
        with self.changed:
            assert self.changed.wait_for(lambda: condition(self.received), timeout_s), (
                f"{what}; events: {[(e.cell, e.event.to_phase) for e in self.received][-30:]}"
            )


def ended(job_ids: dict[str, str]):
    return lambda events: all(
        any(e.cell == c and e.event.job_id == j and e.event.state in TERMINAL_STATES for e in events)
        for c, j in job_ids.items()
    )


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    fr3 = cell_config_with(tmp_path_factory.mktemp("fr3"), robot="fr3")
    cells = [FleetCell(id=A), FleetCell(id=B, cell_config=fr3)]
    with started_fleet(tmp_path_factory.mktemp("fleet"), cells, secure=True) as started:
        session = started.session()
        try:
            yield started, session
        finally:
            session.close()


def reset(session, layouts: dict) -> None:
    for cell, layout in layouts.items():
        assert request(session, f"sonrt/{cell}/sim/reset", SimReset(layout=layout), LayoutReply, 30).layout == layout


def truth(session, cell: str) -> list:
    return request(session, f"sonrt/{cell}/sim/truth", SimTruthRequest(), SimTruth, 10).layout


def sort_both(client, targets: dict) -> dict[str, str]:
    answer = client.post("/sort", json={"targets": {cell: {"target": target} for cell, target in targets.items()}})
    assert answer.status_code == 202, answer.text
    return {a["cell"]: a["job_id"] for a in answer.json()["accepted"]}


def until_ready(client, timeout_s: float = 10.0) -> CellList:
    """GET /cells until every cell is ready (the view follows each job's last event)."""
    deadline = time.monotonic() + timeout_s
    while True:
        cells = CellList.model_validate(client.get("/cells").json())
        if all(v.state == "ready" for v in cells.cells) or time.monotonic() > deadline:
            return cells


def cell_job(started, cell: str, job_id: str) -> JobRecord:
    with api_client(started.cell_api(cell), token=started.token) as client:
        return JobRecord.model_validate(client.get(f"/jobs/{job_id}").json())


def test_two_cells_sort_at_once_each_to_its_own_target_and_nothing_crosses(fleet):
    started, session = fleet
    reset(session, LAYOUTS)
    with started.api_client() as client:
        events = Events(client)
        jobs = sort_both(client, TARGETS)
        events.wait_for(ended(jobs), "both jobs did not end")
        listed = client.get("/jobs").json()["jobs"]
        cells = until_ready(client)
    for cell, job_id in jobs.items():
        job = cell_job(started, cell, job_id)
        assert job.state == "succeeded", job.error
        assert job.initial_shelf == LAYOUTS[cell] and job.final_shelf == TARGETS[cell] == truth(session, cell)
        # every event the fleet saw of this cell is of this cell's job
        assert {e.event.job_id for e in events.received if e.cell == cell} == {job_id}
    assert {(j["cell"], j["job"]["job_id"]) for j in listed} == set(jobs.items())
    assert [(v.cell, v.state, v.shelf.slots) for v in cells.cells] == [
        (A, "ready", TARGETS[A]),
        (B, "ready", TARGETS[B]),
    ]
    # the recording of each job comes from the shared recorder over the bus, through its own cell's API only
    for cell, other in ((A, B), (B, A)):
        with (
            api_client(started.cell_api(cell), token=started.token) as own,
            api_client(started.cell_api(other), token=started.token) as foreign,
        ):
            answer = recording(own, jobs[cell])  # waits out the recorder's linger as the API paces it
            assert answer.status_code == 200 and answer.content[:4] == b"RRF2"
            assert foreign.get(f"/jobs/{jobs[cell]}/recording").status_code == 404
    status = subprocess.run(
        [sys.executable, "-m", "sonrt_tools.cli", "fleet", "status", "--once", "--url", started.api],
        env={**os.environ, "SONRT_API_TOKEN": started.token, "COLUMNS": "200"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert status.returncode == 0, status.stdout + status.stderr
    assert "2 cell(s), 0 lost" in status.stdout and A in status.stdout and "R,G,B,_,_,_" in status.stdout


def test_the_shared_motion_plans_each_cell_to_its_own_robots_joint_ranges(fleet):
    _, session = fleet
    home = list(load_cell_config().poses.home)
    wrist_up = home[:5] + [0.3] + home[6:]  # joint 6 at 0.3 rad: inside a Panda's range, below an FR3's 0.5445
    asked = MotionRequest(primitive="joints", q_goal=wrist_up, q_start=home, speed_factor=0.5)
    plan = request(session, endpoints.motion_plan.key(A), asked, MotionPlanReply, 60)
    assert plan.duration_s > 0
    with pytest.raises(RequestFailed, match="outside the joint limits"):
        request(session, endpoints.motion_plan.key(B), asked, MotionPlanReply, 60)


def test_the_shared_motion_killed_mid_run_pauses_both_cells_until_it_is_back(fleet):
    started, session = fleet
    reset(session, {A: TARGETS[B], B: TARGETS[A]})
    with started.api_client() as client:
        events = Events(client)
        jobs = sort_both(client, {A: TARGETS[A], B: TARGETS[B]})
        moving = lambda evs: all(any(e.cell == c and e.event.to_phase in MOTION_PHASES for e in evs) for c in jobs)  # noqa: E731
        events.wait_for(moving, "the cells did not start moving")
        os.kill(started.service_pid("motion"), signal.SIGKILL)
        killed_at = time.monotonic()
        paused = lambda evs: all(any(e.cell == c and e.event.to_phase == "paused" for e in evs) for c in jobs)  # noqa: E731
        events.wait_for(paused, "both cells did not pause", timeout_s=30)
        FIGURES["fleet: both cells paused after the shared motion was killed"] = f"{time.monotonic() - killed_at:.2f} s"
        views = CellList.model_validate(client.get("/cells").json()).cells
        events.wait_for(ended(jobs), "the jobs did not end after motion came back")
    assert all(v.state == "busy" for v in views) or any(not v.alive["motion"] for v in views)
    for cell, job_id in jobs.items():
        job = cell_job(started, cell, job_id)
        assert job.state == "succeeded", job.error
        assert job.final_shelf == TARGETS[cell] == truth(session, cell)


def test_a_cell_that_goes_away_shows_lost_within_2_s_with_its_job_paused(fleet):
    started, session = fleet
    reset(session, {B: LAYOUTS[B]})
    with started.api_client() as client:
        events = Events(client)
        answer = client.post(f"/cells/{B}/sort", json={"target": TARGETS[B]})
        assert answer.status_code == 202, answer.text
        job_id = answer.json()["job_id"]
        events.wait_for(
            lambda evs: any(e.cell == B and e.event.to_phase in MOTION_PHASES for e in evs),
            "cell B did not start moving",
        )
        os.kill(started.service_pid("executive", cell=B), signal.SIGKILL)
        gone_at = time.monotonic()
        while True:
            views = {v.cell: v for v in CellList.model_validate(client.get("/cells").json()).cells}
            if views[B].state == "lost" or time.monotonic() - gone_at > 10:
                break
        lost_after = time.monotonic() - gone_at
        FIGURES["fleet: a cell whose executive was killed shown lost after"] = f"{lost_after:.2f} s"
        assert views[B].state == "lost" and lost_after < LOST_WITHIN_S
        assert not views[B].alive["executive"] and views[A].state == "ready"
        assert views[B].job.job_id == job_id and views[B].job.phase == "paused" and views[B].job.state == "running"
        refused = client.post(f"/cells/{B}/sort", json={})
        assert refused.status_code == 503 and "lost" in refused.json()["error"]
        unknown = client.post("/cells/nosuchcell/sort", json={})
        assert unknown.status_code == 404
