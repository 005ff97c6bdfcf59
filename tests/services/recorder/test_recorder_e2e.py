"""A real job on the whole cell (`sonrt up`, the cell the end-to-end tests share; a sort posted to the
executive's REST API) and its recording: it exists, loads with rerun's reader, holds the expected entities
and one frame per scan the job made."""

from __future__ import annotations

import io

import pytest

from schemas.executive import JobRecord
from services.recorder import rerun_log as paths
from sonrt.recordings import recording_path
from sonrt_tools.client import api_client
from sonrt_tools.client import recording as recorded
from sonrt_tools.commands.sort import follow
from tests.services.recorder.conftest import finished_recording, transition_lines

pytestmark = pytest.mark.e2e
LAYOUT = ["G", "B", None, "R", None, None]  # the paper's hard case: three moves


@pytest.fixture(scope="module")
def sorted_job(whole_cell):
    """(job record, its recording path) of one sort of LAYOUT into the default target, on the whole cell
    the end-to-end tests share (tests/cell.py), reset first."""
    whole_cell.reset_cell(LAYOUT)
    started = whole_cell.started
    with api_client(started.api, token=started.token) as client:
        answer = client.post("/sort", json={})
        assert answer.status_code == 202, answer.text
        job_id = answer.json()["job_id"]
        follow(client, job_id, io.StringIO())  # returns when the job's event stream ends
        job = JobRecord.model_validate(client.get(f"/jobs/{job_id}").json())
        # the recorder closes the file a linger time after the last event, with the cell still up
        path = recording_path(job_id, started.recordings)
        recording = finished_recording(path)
        downloaded = recorded(client, job_id)  # through the executive's REST API, which asks the recorder over the bus
    assert downloaded.status_code == 200 and downloaded.content == path.read_bytes()
    return job, recording


def test_the_job_succeeded_with_scans(sorted_job):
    job, _ = sorted_job
    assert job.state == "succeeded", job.error
    assert job.moves_done == 3 and job.scans >= 2


def test_the_recording_holds_one_frame_per_scan(sorted_job):
    job, recording = sorted_job
    assert recording.recording_id == job.job_id and recording.blueprints == 1
    per_frame = (paths.RGB, paths.DEPTH, paths.CAMERA, paths.DETECTIONS_2D, paths.DETECTIONS_3D, paths.SEGMENTATION)
    counts = {entity: recording.rows(entity) for entity in per_frame}
    assert counts == dict.fromkeys(per_frame, job.scans), f"{job.scans} scans, retries {job.grasp_retries}"


def test_the_recording_holds_the_robot_the_plots_the_shelf_and_the_job_log(sorted_job):
    job, recording = sorted_job
    assert recording.rows(f"{paths.ROBOT}/panda_hand_0") > 0
    assert recording.rows(paths.JOINT_PLOT) == recording.rows(paths.GRIPPER_PLOT) > 100 * job.robot_motion_s * 0.9
    assert recording.entities[paths.SHELF_SLOTS].static
    perceived = recording.entities[paths.SHELF_PERCEIVED].columns["Boxes3D:labels"]
    assert perceived[-1] == ["R", "G", "B"]  # the last perceived shelf is the target
    transitions = transition_lines(recording)
    assert transitions[0].startswith("queued -> scanning")
    assert transitions[-1].startswith("final_verification -> succeeded")
    lines = [t[0] for t in recording.entities[paths.JOB_LOG].columns["TextLog:text"]]
    assert sum(line.startswith("move ") for line in lines) == job.moves_done
