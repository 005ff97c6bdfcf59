"""The fleet API's routes over a stand-in for its bus side (the real one runs in test_e2e.py): statuses,
the mixed answer of a sort on several cells, tokens."""

from __future__ import annotations

from fastapi.testclient import TestClient

from schemas.executive import JobAccepted, JobRecord
from services.fleet.api import create_app
from services.fleet.link import CellRefused, EventHub
from services.fleet.state import FleetState
from sonrt.credentials import ApiTokens

TOKENS = ApiTokens(operator="fleet-operator-token-of-the-tests", viewer="fleet-viewer-token-of-the-tests")


class Link:
    """What the API asks the bus side, answered as cells `a` (takes jobs) and `b` (busy) would."""

    def __init__(self):
        self.state = FleetState(["a", "b"])
        self.hub = EventHub()
        self.sorted: list[str] = []

    def cells(self):
        return self.state.views()

    def sort(self, cell, request):
        if cell == "b":
            raise CellRefused(409, "cell b: job j0 is active")
        if not self.state.knows(cell):
            raise CellRefused(404, f"no cell {cell!r} in this fleet")
        self.sorted.append(cell)
        return JobAccepted(job_id=f"job-{cell}", state="queued")

    def sort_many(self, requests):
        answers = {}
        for cell, request in requests.items():
            try:
                answers[cell] = self.sort(cell, request)
            except CellRefused as exc:
                answers[cell] = exc
        return answers

    def cancel(self, cell, job_id):
        return JobRecord(job_id=job_id, state="running", phase="scanning", created_at=1.0)

    def jobs(self, limit):
        return [], ["b"]


def client(token: str | None = TOKENS.operator) -> tuple[TestClient, Link]:
    link = Link()
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    return TestClient(create_app(link, TOKENS), headers=headers), link


def test_a_sort_on_several_cells_says_each_cells_answer_and_207_when_one_refused():
    api, link = client()
    both = api.post("/sort", json={"targets": {"a": None, "b": {"target": ["R", None]}}})
    assert both.status_code == 207
    assert {a["cell"]: a["status"] for a in both.json()["accepted"]} == {"a": 202, "b": 409}
    one = api.post("/sort", json={"targets": {"a": {}}})
    assert one.status_code == 202 and one.json()["accepted"][0]["job_id"] == "job-a"
    assert api.post("/sort", json={"targets": {}}).status_code == 422  # no cell named


def test_one_cell_keeps_its_own_refusal_and_an_unknown_cell_is_404():
    api, _ = client()
    assert api.post("/cells/a/sort", json={}).status_code == 202
    busy = api.post("/cells/b/sort", json={})
    assert busy.status_code == 409 and "active" in busy.json()["error"]
    assert api.post("/cells/zz/sort", json={}).status_code == 404
    assert api.get("/cells/zz").status_code == 404
    assert api.post("/cells/a%2Fb/sort", json={}).status_code in (404, 422)  # not a cell id at all
    assert api.get("/jobs").json() == {"jobs": [], "unanswered": ["b"]}


def test_the_fleet_api_needs_the_cells_tokens():
    anonymous, _ = client(token=None)
    assert anonymous.get("/cells").status_code == 401
    assert anonymous.get("/health").status_code == 200
    viewer, link = client(token=TOKENS.viewer)
    assert viewer.get("/cells").status_code == 200
    refused = viewer.post("/cells/a/sort", json={})
    assert refused.status_code == 403 and not link.sorted
