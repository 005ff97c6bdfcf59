"""The REST API over the job runner with a scripted cell: jobs, events, bad input, busy, cancel, restart."""

from __future__ import annotations

import contextlib
import json
import threading

import pytest
from fastapi.testclient import TestClient

from schemas.settings import Policy
from services.executive.api import create_app
from services.executive.cell import DependencyLost
from services.executive.recordings import RecordingMissing
from services.executive.runner import JobRunner
from services.executive.store import JobStore
from sonrt.config import load_cell_config
from sonrt.credentials import ApiTokens
from tests.services.executive.fake_cell import THICKNESS, FakeCell

HARD_CASE = ["G", "B", None, "R", None, None]
TARGET = ["R", "G", "B", None, None, None]
DEPENDENCIES = ("arm", "camera", "motion", "perception", "sorter")
WAIT_S = 10.0
TOKENS = ApiTokens(operator="operator-token-of-the-tests", viewer="viewer-token-of-the-tests")


def api_client(runner: JobRunner, token: str | None = TOKENS.operator) -> TestClient:
    """The API over `runner` in-process, presenting `token` (the operator's by default; None: no token)."""
    headers = {"Authorization": f"Bearer {token}"} if token is not None else {}
    return TestClient(create_app(runner, TOKENS), headers=headers)


class Gate:
    """Holds the job at one primitive until the test opens it."""

    def __init__(self, at: str):
        self.at, self.reached, self.opened = at, threading.Event(), threading.Event()

    def __call__(self, cell: FakeCell, name: str) -> None:
        if name == self.at and not self.opened.is_set():
            self.reached.set()
            assert self.opened.wait(WAIT_S), "the test never opened the gate"


@contextlib.contextmanager
def job_runner(cell, tmp_path, keeper=None):
    """The runner over `cell` with a real job store in `tmp_path` (and a calibration keeper, if given)."""
    store = JobStore(tmp_path / "jobs.sqlite3")
    runner = JobRunner(cell, load_cell_config(), store, DEPENDENCIES, keeper=keeper)
    try:
        yield runner
    finally:
        runner.close()
        store.close()


def finish(runner: JobRunner) -> None:
    assert runner.wait(WAIT_S), "the job did not end"


def sse_events(text: str) -> list[dict]:
    return [json.loads(line[len("data: ") :]) for line in text.splitlines() if line.startswith("data: ")]


def test_sort_runs_to_success_and_reports_everything(client, runner, cell):
    answer = client.post("/sort", json={"target": TARGET})
    assert answer.status_code == 202
    job_id = answer.json()["job_id"]
    assert answer.json()["state"] == "queued"
    finish(runner)
    job = client.get(f"/jobs/{job_id}").json()
    assert job["state"] == "succeeded" and job["error"] is None
    assert job["initial_shelf"] == HARD_CASE and job["final_shelf"] == TARGET and job["target"] == TARGET
    assert job["moves_planned"] == job["moves_done"] == 3 and job["replans"] == 0 and job["grasp_retries"] == 0
    assert job["robot_motion_s"] > 0 and job["finished_at"] >= job["started_at"]
    assert [j["job_id"] for j in client.get("/jobs").json()["jobs"]] == [job_id]
    assert client.get("/shelf").json()["slots"] == TARGET
    events = sse_events(client.get(f"/jobs/{job_id}/events").text)
    assert events[0]["from_phase"] == "queued" and events[-1]["to_phase"] == "succeeded"
    assert [e["move"]["src"] for e in events if e["kind"] == "move"] == [1, 0, 3]
    resumed = sse_events(client.get(f"/jobs/{job_id}/events", headers={"Last-Event-ID": str(events[-3]["seq"])}).text)
    assert resumed == events[-2:]


def test_default_target_comes_from_the_config(client, runner):
    job_id = client.post("/sort").json()["job_id"]
    finish(runner)
    assert client.get(f"/jobs/{job_id}").json()["target"] == load_cell_config().default_target


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        (b'{"target": [', 400, "JSON"),
        (json.dumps({"target": ["R", "G", "B", None, None]}).encode(), 422, "target has 5 slots, the shelf has 6"),
        (
            json.dumps({"target": ["R", "G", "Y", None, None, None]}).encode(),
            422,
            "target[2] = 'Y' is not a known class",
        ),
        (json.dumps({"target": "RGB"}).encode(), 422, "target"),
        (json.dumps({"target": TARGET, "speed": 2}).encode(), 422, "speed"),
        (json.dumps({"target": ["R", "R", "B", None, None, None]}).encode(), 422, "the sorter finds no way"),
        (json.dumps({"target": [None] * 10_000}).encode(), 422, "at most 64 items"),  # a reason, not a slow plan
        (json.dumps({"target": ["R"] * 20_000}).encode(), 413, "over 65536 bytes"),
        (json.dumps({"target": ["R" * 33] + [None] * 5}).encode(), 422, "at most 32 characters"),
        (b"\xc3\x28", 400, "parsing the body"),  # not even UTF-8: FastAPI's own refusal, in the API's shape
    ],
)
def test_bad_input_gets_a_clear_4xx(client, runner, body, status, message):
    answer = client.post("/sort", content=body, headers={"content-type": "application/json"})
    assert answer.status_code == status
    assert message in answer.json()["error"]
    assert client.get("/jobs").json()["jobs"] == []


def test_second_post_while_busy_is_refused_and_the_running_job_is_undisturbed(client, runner, cell):
    gate = Gate("pick 1")
    cell.on_call = gate
    job_id = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    assert gate.reached.wait(WAIT_S)
    busy = client.post("/sort", json={"target": TARGET})
    assert busy.status_code == 409 and job_id in busy.json()["error"]
    assert client.post("/sort", content=b"{oops", headers={"content-type": "application/json"}).status_code == 400
    assert client.post("/sort", json={"target": ["Y"] * 6}).status_code == 422
    running = client.get(f"/jobs/{job_id}").json()
    assert running["state"] == "running" and running["phase"] == "moving_to_pick"
    assert client.get("/health").json()["active_job"] == job_id
    gate.opened.set()
    finish(runner)
    done = client.get(f"/jobs/{job_id}").json()
    assert done["state"] == "succeeded" and done["moves_done"] == 3 and cell.shelf == TARGET
    assert len(client.get("/jobs").json()["jobs"]) == 1


def test_cancel_mid_job(client, runner, cell):
    gate = Gate("pick 1")
    cell.on_call = gate
    job_id = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    assert gate.reached.wait(WAIT_S)
    answer = client.post(f"/jobs/{job_id}/cancel")
    assert answer.status_code == 202
    gate.opened.set()
    finish(runner)
    job = client.get(f"/jobs/{job_id}").json()
    assert job["state"] == "cancelled" and "cancelled by request" in job["error"]
    assert cell.stops >= 1 and "place 2" not in cell.calls
    assert client.post(f"/jobs/{job_id}/cancel").status_code == 409
    assert client.post("/jobs/nope/cancel").status_code == 404
    assert client.get("/jobs/nope").status_code == 404
    assert client.get("/jobs/nope/events").status_code == 404
    # the cell is free again
    assert client.post("/sort", json={"target": TARGET}).status_code == 202


def test_history_survives_a_restart(tmp_path, cell):
    path = tmp_path / "jobs.sqlite3"
    first = JobRunner(cell, load_cell_config(), JobStore(path), DEPENDENCIES)
    job_id = first.submit(TARGET).job_id
    assert first.wait(WAIT_S)
    events = list(first.follow(job_id))
    first.store.close()

    client = api_client(JobRunner(FakeCell(list(TARGET)), load_cell_config(), JobStore(path), DEPENDENCIES))
    job = client.get(f"/jobs/{job_id}").json()
    assert job["state"] == "succeeded" and job["moves_done"] == 3
    assert sse_events(client.get(f"/jobs/{job_id}/events").text) == [e.model_dump(mode="json") for e in events]


def crash_during_the_first_carry(path, cell) -> tuple[JobRunner, Gate, str]:
    """An executive whose job is held in its first place (1 -> 2) with B in the hand, as if it had died there."""
    gate = Gate("place 2")
    cell.on_call = gate
    crashed = JobRunner(cell, load_cell_config(), JobStore(path), DEPENDENCIES)
    job_id = crashed.submit(TARGET).job_id
    assert gate.reached.wait(WAIT_S)
    return crashed, gate, job_id


def world_after_the_crash() -> FakeCell:
    """What the restarted executive finds: B still in the hand (motion finished the pick), slot 1 empty."""
    return FakeCell(["G", None, None, "R", None, None], held="B", width=THICKNESS)


def test_a_job_a_stopped_executive_left_active_is_interrupted_and_resumes_with_the_book_in_the_hand(tmp_path, cell):
    path = tmp_path / "jobs.sqlite3"
    crashed, gate, job_id = crash_during_the_first_carry(path, cell)
    # a second executive opens the same database while the first one's job is still "running"
    world = world_after_the_crash()
    restarted = JobRunner(world, load_cell_config(), JobStore(path), DEPENDENCIES)
    client = api_client(restarted)
    job = client.get(f"/jobs/{job_id}").json()
    assert (job["state"], job["phase"]) == ("interrupted", "interrupted") and "executive stopped" in job["error"]
    assert job["move_in_progress"] == {"item": "B", "src": 1, "dst": 2}
    assert world.motions() == []  # an interrupted job waits for a person's resume (the default policy)
    answer = client.post(f"/jobs/{job_id}/resume")
    assert answer.status_code == 202, answer.text
    finish(restarted)
    job = client.get(f"/jobs/{job_id}").json()
    assert job["state"] == "succeeded" and job["resumed_runs"] == 1 and job["error"] is None
    assert world.motions()[0] == "place 2" and world.shelf == TARGET  # the carry in the hand went on first
    events = sse_events(client.get(f"/jobs/{job_id}/events").text)
    assert [e["seq"] for e in events] == list(range(len(events)))  # both runs, one numbering
    assert any(e["to_phase"] == "verifying_grasp" and "does the hand still hold" in e["reason"] for e in events)
    gate.opened.set()
    crashed.close()


def test_the_resume_restart_policy_runs_an_interrupted_job_on_by_itself(tmp_path, cell):
    path = tmp_path / "jobs.sqlite3"
    crashed, gate, job_id = crash_during_the_first_carry(path, cell)
    world = world_after_the_crash()
    restarted = JobRunner(world, load_cell_config(), JobStore(path), DEPENDENCIES, policy=Policy(on_restart="resume"))
    finish(restarted)
    assert restarted.get(job_id).state == "succeeded" and world.shelf == TARGET
    gate.opened.set()
    crashed.close()


def test_a_job_that_needs_help_holds_the_cell_until_a_person_resumes_it(client, runner, cell):
    cell.drops = {1: None}  # G falls off the shelf in the second carry
    job_id = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    job = wait_for(client, runner, job_id, "needs_help")
    assert "G book not on the shelf: put it in slot 1" in job["help_needed"]
    busy = client.post("/sort", json={"target": TARGET})
    assert (
        busy.status_code == 409
        and "needs help" in busy.json()["error"]
        and f"/jobs/{job_id}/resume" in busy.json()["error"]
    )
    cell.off_shelf.remove("G")
    cell.shelf[1] = "G"  # a person puts it back
    assert client.post(f"/jobs/{job_id}/resume").status_code == 202
    finish(runner)
    job = client.get(f"/jobs/{job_id}").json()
    assert job["state"] == "succeeded" and job["helped"] == 1 and cell.shelf == TARGET
    again = client.post(f"/jobs/{job_id}/resume")
    assert again.status_code == 409 and "only a job that needs help or was interrupted resumes" in again.json()["error"]
    assert client.post("/jobs/nope/resume").status_code == 404


def wait_for(client, runner: JobRunner, job_id: str, state: str) -> dict:
    """Follow the job's events until it is in `state` (the events are the condition, not a sleep)."""
    for event in runner.follow(job_id, keepalive_s=WAIT_S):
        assert event is not None, f"no event within {WAIT_S} s"
        if event.state == state:
            break
    job = client.get(f"/jobs/{job_id}").json()
    assert job["state"] == state, job
    return job


def test_stopping_the_executive_cancels_the_active_job_and_says_why(tmp_path, cell):
    gate = Gate("pick 1")
    cell.on_call = gate
    cell.stop = gate.opened.set  # the motion in flight ends when the cancel stops the arm
    runner = JobRunner(cell, load_cell_config(), JobStore(tmp_path / "jobs.sqlite3"), DEPENDENCIES)
    job_id = runner.submit(TARGET).job_id
    assert gate.reached.wait(WAIT_S)
    runner.close(timeout_s=WAIT_S)
    job = runner.get(job_id)
    assert job.state == "cancelled" and job.error.startswith("cancelled: the executive is stopping during")


def test_health_lists_the_dependencies(client, cell):
    assert client.get("/health").json() == {"ok": True, "alive": dict.fromkeys(DEPENDENCIES, True), "active_job": None}
    cell.missing = {"motion"}
    health = client.get("/health").json()
    assert health["ok"] is False and health["alive"]["motion"] is False and health["alive"]["sorter"] is True


def test_sorter_unreachable_at_submit_is_a_503(client, cell):
    def no_sorter(c: FakeCell, name: str) -> None:
        if name == "plan":
            raise DependencyLost({"sorter"}, "no reply within 5 s")

    cell.on_call = no_sorter
    answer = client.post("/sort", json={"target": TARGET})
    assert answer.status_code == 503 and "sorter lost" in answer.json()["error"]


def test_feasibility_is_checked_on_the_book_set_not_on_a_stale_scan(client, runner, cell):
    cell.drops = {0: None}  # the first book falls off the shelf: the job needs help, the last scan lacks it
    first = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    wait_for(client, runner, first, "needs_help")
    assert client.post(f"/jobs/{first}/cancel").status_code == 202  # nobody will help: the operator gives up
    finish(runner)
    assert client.get(f"/jobs/{first}").json()["state"] == "cancelled"
    assert "B" not in client.get("/shelf").json()["slots"]
    cell.shelf, cell.off_shelf, cell.drops = list(HARD_CASE), [], {}  # someone put it back
    second = client.post("/sort", json={"target": TARGET})
    assert second.status_code == 202
    finish(runner)
    assert client.get(f"/jobs/{second.json()['job_id']}").json()["state"] == "succeeded"
    assert cell.plans[0][0] == ("R", "G", "B", None, None, None)  # the book set, asked at the first POST


class Recordings:
    """The recorder as the API reaches it (services.executive.recordings.BusRecordings over the bus): the
    recordings written so far, and those still being written."""

    def __init__(self):
        self.written: dict[str, bytes] = {}
        self.writing: set[str] = set()
        self.chunk_bytes = 4

    def open(self, job_id: str):
        if job_id in self.writing:
            raise RecordingMissing("in_progress", f"job {job_id}'s recording is still being written")
        if job_id not in self.written:
            raise RecordingMissing("not_found", f"job {job_id} has no recording")
        data = self.written[job_id]
        return len(data), iter([data[k : k + self.chunk_bytes] for k in range(0, len(data), self.chunk_bytes)])


def test_a_jobs_recording_is_served_once_the_recorder_wrote_it(runner):
    recordings = Recordings()
    client = TestClient(
        create_app(runner, TOKENS, recordings=recordings), headers={"Authorization": f"Bearer {TOKENS.operator}"}
    )
    job_id = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    finish(runner)
    missing = client.get(f"/jobs/{job_id}/recording")
    assert missing.status_code == 404 and "no recording" in missing.json()["error"]
    recordings.writing.add(job_id)
    writing = client.get(f"/jobs/{job_id}/recording")
    assert writing.status_code == 409 and "still being written" in writing.json()["error"]
    assert writing.headers["retry-after"] == "2"
    recordings.writing.clear()
    recordings.written[job_id] = b"RRF2 recording"
    answer = client.get(f"/jobs/{job_id}/recording")
    assert answer.status_code == 200 and answer.content == b"RRF2 recording"  # in chunks, whole
    assert answer.headers["content-length"] == "14" and f"{job_id}.rrd" in answer.headers["content-disposition"]
    assert client.get("/jobs/nope/recording").status_code == 404
    unreachable = api_client(runner).get(f"/jobs/{job_id}/recording")  # an executive with no way to a recorder
    assert unreachable.status_code == 503


def test_openapi_documents_the_endpoints(client):
    paths = client.get("/openapi.json").json()["paths"]
    assert {
        "/sort",
        "/jobs",
        "/jobs/{job_id}",
        "/jobs/{job_id}/events",
        "/jobs/{job_id}/cancel",
        "/jobs/{job_id}/recording",
        "/shelf",
        "/health",
    } <= set(paths)


PROTECTED = [
    ("post", "/sort"),
    ("post", "/calibrate"),
    ("get", "/calibration"),
    ("delete", "/calibration"),
    ("get", "/jobs"),
    ("get", "/jobs/j1"),
    ("get", "/jobs/j1/events"),
    ("post", "/jobs/j1/cancel"),
    ("post", "/jobs/j1/resume"),
    ("get", "/jobs/j1/recording"),
    ("get", "/shelf"),
]
CHANGES = [(method, path) for method, path in PROTECTED if method != "get"]


@pytest.mark.parametrize("token", [None, "not-a-token-of-this-cell", TOKENS.operator[:-1]])
@pytest.mark.parametrize(("method", "path"), PROTECTED)
def test_without_a_valid_token_every_route_but_health_is_401_with_a_challenge(runner, method, path, token, caplog):
    client = api_client(runner, token)
    answer = client.request(method, path)
    assert answer.status_code == 401, answer.text
    assert answer.headers["www-authenticate"].startswith("Bearer")
    assert "bearer token" in answer.json()["error"]
    assert "refused (401)" in caplog.text and (token is None or token not in caplog.text)  # logged, never the token
    assert runner.jobs(10) == []


@pytest.mark.parametrize(("method", "path"), CHANGES)
def test_the_viewer_may_read_but_what_changes_the_cell_is_403(runner, method, path):
    viewer = api_client(runner, TOKENS.viewer)
    answer = viewer.request(method, path)
    assert answer.status_code == 403 and "operator" in answer.json()["error"]
    assert runner.jobs(10) == []


def test_the_viewer_reads_jobs_events_and_the_shelf_and_health_needs_no_token(client, runner):
    job_id = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    finish(runner)
    viewer, anonymous = api_client(runner, TOKENS.viewer), api_client(runner, None)
    assert viewer.get(f"/jobs/{job_id}").json()["state"] == "succeeded"
    assert [e["to_phase"] for e in sse_events(viewer.get(f"/jobs/{job_id}/events").text)][-1] == "succeeded"
    assert viewer.get("/shelf").status_code == 200 and viewer.get("/jobs").status_code == 200
    assert anonymous.get("/health").status_code == 200


def test_the_openapi_document_declares_the_bearer_scheme_and_the_cells_own_target(client):
    document = client.get("/openapi.json").json()
    assert document["components"]["securitySchemes"]["HTTPBearer"] == {
        "type": "http",
        "scheme": "bearer",
        "description": "the operator token (everything) or the viewer token (reading)",
    }
    operations = [(path, method, op) for path, item in document["paths"].items() for method, op in item.items()]
    assert all(op.get("security") == [{"HTTPBearer": []}] for path, _, op in operations if path != "/health")
    assert "security" not in document["paths"]["/health"]["get"]
    target = next(
        o
        for o in document["components"]["schemas"]["SortRequest"]["properties"]["target"]["anyOf"]
        if o.get("type") == "array"
    )
    assert (target["minItems"], target["maxItems"]) == (6, 6)
    assert target["items"]["anyOf"][0]["enum"] == [*sorted(load_cell_config().classes), "*"]


def test_a_body_streamed_past_the_limit_is_413_without_a_length(client, runner):
    def chunks():
        for _ in range(100):
            yield b" " * 1024  # 100 KiB of whitespace: valid JSON padding, over the limit

    answer = client.post("/sort", content=chunks(), headers={"content-type": "application/json"})
    assert answer.status_code == 413 and "over" in answer.json()["error"]
    assert runner.jobs(10) == []


def test_a_last_event_id_that_is_not_a_sequence_number_is_a_clear_422(client, runner):
    job_id = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    finish(runner)
    answer = client.get(f"/jobs/{job_id}/events", headers={"Last-Event-ID": "null"})
    assert answer.status_code == 422 and "last-event-id" in answer.json()["error"]
    resumed = sse_events(client.get(f"/jobs/{job_id}/events", headers={"Last-Event-ID": "2"}).text)
    assert resumed[0]["seq"] == 3
