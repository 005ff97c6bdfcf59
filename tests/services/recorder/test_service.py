"""The recorder as a user runs it (`sonrt up recorder`), fed over Zenoh with the messages a job puts on the bus."""

from __future__ import annotations


import pytest
import zenoh

from schemas.keys import Keys
from services.recorder import rerun_log as paths
from schemas.fleet import RecordingChunk, RecordingRequest
from sonrt.bus import RequestFailed, alive_services, encode, request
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
    wait_until(in_progress(directory / CELL / "bus1.rrd").is_file, "the recording of job bus1 was not opened")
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
    recording = finished_recording(directory / CELL / "bus1.rrd")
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
    recording = finished_recording(directory / CELL / "bus2.rrd")
    assert transition_lines(recording)[-1] == "scanning -> cancelled [cancelled]: scanning done"
    assert "recorder" in alive_services(session, KEYS)


def test_a_closed_recording_is_served_over_the_bus_in_chunks(recordings):
    session, directory = recordings
    events = job_events("bus3", ["queued", "scanning", "succeeded"])
    put(session, KEYS.executive_events, events[0])
    wait_until(in_progress(directory / CELL / "bus3.rrd").is_file, "the recording of job bus3 was not opened")
    with pytest.raises(RequestFailed) as writing:  # open while its job runs, and a linger time after
        request(session, KEYS.recorder_recording, RecordingRequest(job_id="bus3"), RecordingChunk)
    assert writing.value.kind == "in_progress"
    for event in events[1:]:
        put(session, KEYS.executive_events, event)
    finished_recording(directory / CELL / "bus3.rrd")
    whole = (directory / CELL / "bus3.rrd").read_bytes()
    served, offset = b"", 0
    while offset < len(whole):
        chunk = request(session, KEYS.recorder_recording, RecordingRequest(job_id="bus3", offset=offset, max_bytes=1000), RecordingChunk)
        assert chunk.total_bytes == len(whole) and len(chunk.data) <= 1000
        served, offset = served + chunk.data, offset + len(chunk.data)
    assert served == whole
    with pytest.raises(RequestFailed) as missing:
        request(session, KEYS.recorder_recording, RecordingRequest(job_id="nojob"), RecordingChunk)
    assert missing.value.kind == "not_found"
    with pytest.raises(RequestFailed) as stranger:  # a cell this recorder does not record
        request(session, Keys("othercell").recorder_recording, RecordingRequest(job_id="bus3"), RecordingChunk)
    assert stranger.value.kind == "unknown_cell"
