"""The recorder as a user runs it (`sonrt up recorder`), fed over Zenoh with the messages a job puts on the bus."""

from __future__ import annotations


import pytest
import zenoh

from schemas.keys import Keys
from services.recorder import rerun_log as paths
from sonrt.bus import alive_services, encode
from sonrt.recordings import in_progress
from tests.conftest import running_cell
from tests.services.recorder.conftest import finished_recording, job_events, transition_lines, wait_until

pytestmark = pytest.mark.e2e
CELL = "recordertest"
KEYS = Keys(CELL)
PHASES = ["queued", "scanning", "planning", "final_verification", "succeeded"]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    directory = tmp_path_factory.mktemp("recordings")
    with running_cell(["recorder"], CELL, env={"SONRT_RECORDINGS_DIR": str(directory)}) as session:
        yield session, directory


def put(session, key: str, message) -> None:
    """Publish as a driver that must not lose a sample does (a burst of 2 MB frames overflows Drop)."""
    payload, encoding = encode(message)
    session.put(key, payload, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK)


def test_a_job_on_the_bus_becomes_its_recording(recordings, scanned):
    session, directory = recordings
    events = job_events("bus1", PHASES)
    put(session, KEYS.executive_events, events[0])
    wait_until(in_progress(directory / "bus1.rrd").is_file, "the recording of job bus1 was not opened")
    for trajectory, frame, detections, masks in zip(
        scanned.trajectories, scanned.frames, scanned.detections, scanned.masks
    ):
        put(session, KEYS.motion_trajectories, trajectory)
        put(session, KEYS.camera_frames, frame)
        put(session, KEYS.perception_detections, detections)
        put(session, KEYS.perception_masks, masks)
    for state in scanned.states:
        put(session, KEYS.arm_state, state)
    for event in events[1:]:
        put(session, KEYS.executive_events, event)
    recording = finished_recording(directory / "bus1.rrd")
    assert recording.blueprints == 1
    assert recording.rows(paths.RGB) == recording.rows(paths.DEPTH) == len(scanned.frames)
    assert recording.rows(paths.DETECTIONS_3D) == recording.rows(paths.SEGMENTATION) == len(scanned.frames)
    assert recording.rows(paths.PLANNED_PATH) == len(scanned.trajectories)
    assert recording.rows(paths.JOINT_PLOT) == len(scanned.states)
    transitions = transition_lines(recording)
    assert len(transitions) == len(events)
    assert transitions[-1] == "final_verification -> succeeded [succeeded]: final_verification done"


def test_a_bad_sample_is_dropped_and_the_recorder_keeps_recording(recordings):
    session, directory = recordings
    session.put(KEYS.arm_state, b'{"q": [1, 2]}')
    events = job_events("bus2", ["queued", "scanning", "cancelled"])
    for event in events:
        put(session, KEYS.executive_events, event)
    recording = finished_recording(directory / "bus2.rrd")
    assert transition_lines(recording)[-1] == "scanning -> cancelled [cancelled]: scanning done"
    assert "recorder" in alive_services(session, KEYS)
