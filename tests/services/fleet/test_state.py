"""The fleet's view of its cells, from their tokens and statuses (pure; the bus side feeds it)."""

from __future__ import annotations

from schemas.executive import Health, JobRecord, ShelfView
from schemas.fleet import CellStatus
from schemas.interface import CELL_ROLES, SERVICE_ROLES
from services.fleet.state import FleetState, as_paused


class Clock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def job(state: str = "running", phase: str = "moving_to_pick") -> JobRecord:
    return JobRecord(job_id="j1", state=state, phase=phase, created_at=1.0, moves_planned=3, moves_done=1)


def status(cell: str, at: float, active: JobRecord | None = None) -> CellStatus:
    return CellStatus(
        cell=cell,
        at=at,
        state="busy" if active is not None else "idle",
        active_job=active,
        latest_job=active,
        shelf=ShelfView(slots=["R", None]),
        health=Health(ok=True, alive={}),
    )


def all_up(state: FleetState, cell: str) -> None:
    for role in SERVICE_ROLES:
        state.token(cell, role, True)


def test_a_cell_is_lost_until_its_own_services_are_up_and_again_when_one_goes():
    clock = Clock()
    state = FleetState(["a", "b"], clock)
    assert [v.state for v in state.views()] == ["lost", "lost"]
    all_up(state, "a")
    assert state.view("a").state == "ready" and state.view("a").lost_at is None
    clock.now = 1005.0
    assert state.token("a", "perception", False)  # the change is reported
    view = state.view("a")
    assert view.state == "lost" and view.lost_at == 1005.0 and not view.alive["perception"]
    assert not state.token("a", "executive", False)  # still lost: no news
    state.token("a", "perception", True)
    state.token("a", "executive", True)
    assert state.view("a").state == "ready"


def busy_cell() -> FleetState:
    """Cell `a` with every service up and a job moving."""
    state = FleetState(["a"], Clock())
    all_up(state, "a")
    state.status(status("a", 1.0, job()))
    return state


def test_a_shared_service_going_does_not_lose_the_cell_the_executive_pauses_its_job_itself():
    state = busy_cell()
    state.token("a", "motion", False)
    view = state.view("a")
    assert view.state == "busy" and not view.alive["motion"] and view.job.phase == "moving_to_pick"


def test_a_lost_cells_running_job_is_shown_paused_never_ended():
    state = busy_cell()
    state.token("a", "executive", False)
    view = state.view("a")
    assert view.state == "lost" and view.job.phase == "paused" and view.job.state == "running"
    assert as_paused(job(state="succeeded", phase="succeeded")).phase == "succeeded"  # an ended job stays so


def test_an_older_status_does_not_overwrite_a_newer_one_and_strangers_are_ignored():
    state = FleetState(["a"], Clock())
    all_up(state, "a")
    state.status(status("a", 2.0, job()))
    state.status(status("a", 1.0))  # a poll's answer overtaken by the one an event asked for
    assert state.view("a").job is not None
    state.status(status("x", 3.0))
    assert not state.token("x", "executive", True) and not state.knows("x")
    assert set(CELL_ROLES) <= set(SERVICE_ROLES)
