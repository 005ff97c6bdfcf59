"""The whole cell as real processes (`sonrt up`: router, sim_arm, perception, sorter, motion, executive,
recorder) on a real Zenoh session with real MuJoCo physics, driven through the REST API like a user; the
cell the end-to-end tests share (tests/cell.py), reset before each test.

Only the tests read simulation truth (and disturb or fault the simulator); the executive never does.
"""

from __future__ import annotations

import re

import pytest

from schemas.executive import JobEvent
from schemas.sim import FaultReply, LayoutReply, SimDisturb, SimFault
from tests.cell import HARD_CASE, TARGET

pytestmark = pytest.mark.e2e


@pytest.fixture
def cell(whole_cell):
    whole_cell.reset_cell()
    return whole_cell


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
