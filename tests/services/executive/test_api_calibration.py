"""The calibration endpoints over the job runner with a scripted cell and a real calibration keeper
(a real file in a temporary folder): a calibration job, 409 while one runs, the mount in force, removing
it, a refused file at start, and bad bodies."""

from __future__ import annotations

import json

import pytest

from schemas.calibration import CalibrationChanged
from services.executive.calibration_keeper import CalibrationKeeper
from sonrt.config import load_cell_config
from tests.services.executive.fake_cell import FakeCell
from tests.services.executive.test_api import HARD_CASE, TARGET, Gate, api_client, finish, job_runner, sse_events


@pytest.fixture
def announced():
    return []


@pytest.fixture
def keeper(tmp_path, announced):
    config = load_cell_config()
    return CalibrationKeeper("cell1", config.camera, announced.append, tmp_path / "calibration.json")


@pytest.fixture
def cell():
    return FakeCell(list(HARD_CASE))


@pytest.fixture
def runner(cell, keeper, tmp_path):
    with job_runner(cell, tmp_path, keeper) as runner:
        yield runner


@pytest.fixture
def client(runner):
    return api_client(runner)


def test_a_calibration_job_writes_the_file_announces_it_and_shows_in_get_calibration(client, runner, keeper, announced):
    assert client.get("/calibration").json()["source"] == "cell_config"
    answer = client.post("/calibrate", json={"views": 12})
    assert answer.status_code == 202 and answer.json()["state"] == "queued"
    finish(runner)
    job = client.get(f"/jobs/{answer.json()['job_id']}").json()
    assert job["state"] == "succeeded" and job["kind"] == "calibrate" and job["calibration_applied"] is True
    status = client.get("/calibration").json()
    assert status["source"] == "calibration" and status["mount"]["xyz"] == [0.07, 0.0, 0.04]
    assert status["calibration"]["job_id"] == job["job_id"] and status["calibration"]["views_used"] == 12
    assert json.loads(keeper.path.read_text())["mount"]["xyz"] == [0.07, 0.0, 0.04]
    assert [type(a) for a in announced] == [CalibrationChanged] and announced[0].calibration.job_id == job["job_id"]
    events = sse_events(client.get(f"/jobs/{job['job_id']}/events").text)
    assert sum(e["kind"] == "progress" for e in events) == 12 and any(e["kind"] == "calibration" for e in events)


def test_calibrate_while_a_job_runs_is_409_and_the_job_goes_on(client, runner, cell):
    gate = Gate("pick 1")
    cell.on_call = gate
    job_id = client.post("/sort", json={"target": TARGET}).json()["job_id"]
    assert gate.reached.wait(10)
    busy = [client.post("/calibrate", json={}), client.delete("/calibration")]
    gate.opened.set()
    assert [a.status_code for a in busy] == [409, 409] and job_id in busy[0].json()["error"]
    finish(runner)
    assert client.get(f"/jobs/{job_id}").json()["state"] == "succeeded"


def test_a_dry_run_leaves_the_mount_in_force_as_it_was(client, runner, keeper, announced):
    job_id = client.post("/calibrate", json={"dry_run": True}).json()["job_id"]
    finish(runner)
    job = client.get(f"/jobs/{job_id}").json()
    assert job["state"] == "succeeded" and job["calibration"] is not None and job["calibration_applied"] is False
    assert client.get("/calibration").json()["source"] == "cell_config" and announced == [] and not keeper.path.exists()


def test_delete_calibration_goes_back_to_cell_yaml_and_keeps_the_file_aside(client, runner, keeper, announced):
    client.post("/calibrate", json={})
    finish(runner)
    status = client.delete("/calibration")
    assert status.status_code == 200 and status.json()["source"] == "cell_config"
    assert status.json()["mount"] == load_cell_config().camera.mount.model_dump(mode="json")
    assert not keeper.path.exists() and keeper.path.with_name(keeper.path.name + ".removed").exists()
    assert announced[-1].calibration is None


@pytest.mark.parametrize(
    "body, status",
    [({"views": 3}, 422), ({"views": 1000}, 422), ({"views": 15, "extra": 1}, 422), ({"dry_run": "maybe"}, 422)],
)
def test_bad_calibrate_bodies_are_refused_with_a_reason(client, body, status):
    answer = client.post("/calibrate", json=body)
    assert answer.status_code == status and answer.json()["error"]


def test_a_corrupt_calibration_file_is_refused_at_start_and_get_calibration_says_why(tmp_path):
    path = tmp_path / "calibration.json"
    path.write_text('{"format": "sonrt.camera_calibration", "version": 1, "cell": "cell1", "mount_xyz": [NaN, 0, 0]}')
    keeper = CalibrationKeeper("cell1", load_cell_config().camera, lambda change: None, path)
    status = keeper.status()
    assert status.source == "cell_config" and "not a camera calibration" in status.problem
