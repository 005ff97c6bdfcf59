"""The whole cell as real processes (`sonrt up`: router, sim_arm, perception, sorter, motion, executive)
on a real Zenoh session with real MuJoCo physics, driven through the REST API like a user.

Only this test reads simulation truth (and disturbs or faults the simulator); the executive never does.
"""

from __future__ import annotations

import contextlib
import re

import httpx
import pytest

from schemas.executive import JobEvent, JobRecord
from schemas.sim import FaultReply, LayoutReply, SimDisturb, SimFault, SimReset, SimTruth, SimTruthRequest
from sonrt.bus import ServiceNode, request
from sonrt.config import load_cell_config
from sonrt_tools.client import job, job_events
from sonrt_tools.harness import started_cell

pytestmark = pytest.mark.e2e

CELL = "e2eexec"
TARGET = ["R", "G", "B", None, None, None]
HARD_CASE = ["G", "B", None, "R", None, None]
SHELF = load_cell_config().shelf
JOB_TIMEOUT_S = 600.0


class Cell:
    def __init__(self, api: httpx.Client, node: ServiceNode):
        self.api, self.node, self.keys = api, node, node.keys

    def sim(self, key: str, message, reply):
        return request(self.node.session, key, message, reply, timeout_s=30.0)

    def reset(self, **kwargs) -> list:
        return self.sim(self.keys.sim_reset, SimReset(**kwargs), LayoutReply).layout

    def truth(self) -> list:
        return self.sim(self.keys.sim_truth, SimTruthRequest(), SimTruth).layout

    def start(self, target=TARGET) -> str:
        answer = self.api.post("/sort", json={"target": target})
        assert answer.status_code == 202, answer.text
        return answer.json()["job_id"]

    def follow(self, job_id: str, on_event=None) -> JobRecord:
        """Read the job's SSE stream to its end, calling `on_event` for each event; return the record."""
        for event in job_events(self.api, job_id, read_timeout_s=JOB_TIMEOUT_S):
            if on_event is not None:
                on_event(event)
        return job(self.api, job_id)

    def sort(self, target=TARGET, on_event=None) -> JobRecord:
        return self.follow(self.start(target), on_event)


@contextlib.contextmanager
def cell_over_rest(
    tmp_path_factory, cell: str, services: list[str], dependency_timeout_s: float, make=Cell, env: dict | None = None
):
    """`sonrt up SERVICES` through the one harness (free ports, throw-away files, ready on liveliness),
    `env` on top; yields `make(api, node, endpoint, env)`-built access to it (REST for the job, sim keys
    for truth)."""
    settings = {"SONRT_DEPENDENCY_TIMEOUT_S": str(dependency_timeout_s), **(env or {})}
    with started_cell(tmp_path_factory.mktemp(cell), services, cell=cell, env=settings) as started:
        node = ServiceNode("e2e", session=started.session(), cell=cell)
        try:
            with started.api_client() as api:
                yield make(api, node, started.endpoint, started.env)
        finally:
            node.close()


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    with cell_over_rest(tmp_path_factory, CELL, [], 20, make=lambda api, node, _endpoint, _env: Cell(api, node)) as c:
        yield c


def test_the_papers_hard_case_sorts_in_the_minimal_three_moves(cell):
    cell.reset(layout=HARD_CASE)
    job = cell.sort()
    assert job.state == "succeeded", job.error
    assert job.moves_done == 3 and job.replans == 0
    assert job.initial_shelf == HARD_CASE and job.final_shelf == TARGET
    assert cell.truth() == TARGET


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_seeded_random_layouts_end_sorted(cell, seed):
    layout = cell.reset(seed=seed)
    job = cell.sort()
    assert job.state == "succeeded", f"{layout}: {job.error}"
    assert job.initial_shelf == layout
    assert cell.truth() == TARGET


def test_a_person_moving_a_book_mid_job_is_noticed_and_replanned(cell):
    cell.reset(layout=HARD_CASE)
    disturbed: list[list] = []

    def person(event: JobEvent) -> None:
        # after the first move (B 1->2) the shelf is G,_,B,R,_,_: R goes from slot 3 to slot 5
        if event.kind == "move" and event.move.index == 0:
            disturbed.append(cell.sim(cell.keys.sim_disturb, SimDisturb(src=3, dst=5), LayoutReply).layout)

    job = cell.sort(on_event=person)
    assert disturbed == [["G", None, "B", None, None, "R"]]
    assert job.state == "succeeded", job.error
    assert job.replans >= 1
    assert cell.truth() == TARGET


def test_a_grasp_that_slips_at_the_lift_is_caught_and_retried_and_the_job_succeeds(cell):
    cell.reset(layout=HARD_CASE)
    fault = cell.sim(cell.keys.sim_fault, SimFault(slip_next_grasp=True, slip_when="lift"), FaultReply)
    assert fault.slip_next_grasp and fault.slip_when == "lift"
    events: list[JobEvent] = []
    job = cell.sort(on_event=events.append)
    assert job.state == "succeeded", job.error
    assert job.grasp_retries == 1 and job.moves_done == 3
    assert any(re.search(r"grasp 1 failed", e.reason) for e in events), [e.reason for e in events]
    assert cell.truth() == TARGET
    cell.sim(cell.keys.sim_fault, SimFault(slip_when="transfer"), FaultReply)


def test_bad_input_while_busy_gets_4xx_and_the_running_job_is_undisturbed(cell):
    cell.reset(layout=HARD_CASE)
    job_id = cell.start()
    bad = [
        cell.api.post("/sort", content=b'{"target": [', headers={"content-type": "application/json"}),
        cell.api.post("/sort", json={"target": ["R", "G", "B"]}),
        cell.api.post("/sort", json={"target": ["R", "G", "Y", None, None, None]}),
        cell.api.post("/sort", json={"target": TARGET}),
    ]
    assert [a.status_code for a in bad] == [400, 422, 422, 409]
    assert all(a.json()["error"] for a in bad)
    job = cell.follow(job_id)
    assert job.state == "succeeded", job.error
    assert cell.truth() == TARGET
    infeasible = cell.api.post("/sort", json={"target": ["R", "R", "B", None, None, None]})
    assert infeasible.status_code == 422 and "sorter" in infeasible.json()["error"]
