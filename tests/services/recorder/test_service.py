"""The recorder as a user runs it (`sonrt up recorder`), fed over Zenoh with the messages a job puts on the bus."""

from __future__ import annotations

import tempfile
from pathlib import Path

import psutil
import pytest
import zenoh

from schemas.fleet import RecordingChunk, RecordingRequest
from schemas.keys import Keys
from services.recorder import rerun_log as paths
from sonrt.bus import RequestFailed, alive_services, encode, request
from sonrt.recordings import in_progress
from sonrt_tools.harness import started_cell
from tests.services.recorder.conftest import finished_recording, job_events, transition_lines, wait_until

pytestmark = pytest.mark.e2e
CELL = "recordertest"
KEYS = Keys(CELL)
PHASES = ["queued", "scanning", "planning", "final_verification", "succeeded"]


LINGER_S = 0.3  # short, so that thirty jobs' recordings close in seconds
# Zenoh maps a sender's shared-memory segments once, on a later large frame than the first, with a
# watchdog thread while it confirms them: the only growth after the first job that is not a leak
SHM_THREADS, SHM_FDS = 1, 2


@pytest.fixture(scope="module")
def recorder_cell(tmp_path_factory):
    directory = tmp_path_factory.mktemp("recordings")
    env = {"SONRT_RECORDINGS_DIR": str(directory), "SONRT_RECORDER_LINGER_S": str(LINGER_S)}
    with (
        tempfile.TemporaryDirectory(prefix="sonrt-cell-") as workdir,
        started_cell(Path(workdir), ["recorder"], cell=CELL, env=env) as started,
    ):
        session = started.session()
        try:
            yield session, directory, psutil.Process(started.service_pid("recorder"))
        finally:
            session.close()


@pytest.fixture(scope="module")
def recordings(recorder_cell):
    session, directory, _ = recorder_cell
    return session, directory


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
        chunk = request(
            session,
            KEYS.recorder_recording,
            RecordingRequest(job_id="bus3", offset=offset, max_bytes=1000),
            RecordingChunk,
        )
        assert chunk.total_bytes == len(whole) and len(chunk.data) <= 1000
        served, offset = served + chunk.data, offset + len(chunk.data)
    assert served == whole
    with pytest.raises(RequestFailed) as missing:
        request(session, KEYS.recorder_recording, RecordingRequest(job_id="nojob"), RecordingChunk)
    assert missing.value.kind == "not_found"
    with pytest.raises(RequestFailed) as stranger:  # a cell this recorder does not record
        request(session, Keys("othercell").recorder_recording, RecordingRequest(job_id="bus3"), RecordingChunk)
    assert stranger.value.kind == "unknown_cell"


def test_after_every_recording_the_recorder_is_back_to_its_threads_and_descriptors(recorder_cell, scanned):
    """Thirty-odd jobs through the real process, real files: succeeded, failed, cancelled, and jobs that start
    while the last one's recording still lingers. Each closed recording leaves nothing behind (it left four
    threads and about 2 MB before the SDK's streams were released)."""
    session, directory, recorder = recorder_cell

    def record(job_id: str, end: str, *, wait: bool = True) -> None:
        events = job_events(job_id, ["queued", "scanning", end])
        put(session, KEYS.executive_events, events[0])
        for state in scanned.states[:20]:
            put(session, KEYS.arm_state, state)
        put(session, KEYS.camera_frames, scanned.frames[0])
        put(session, KEYS.perception_detections, scanned.detections[0])
        for event in events[1:]:
            put(session, KEYS.executive_events, event)
        if wait:  # (which recording a frame lands in, when jobs follow closely, is Zenoh's order across keys)
            finished_recording(directory / CELL / f"{job_id}.rrd")

    def back_to_baseline() -> bool:
        return recorder.num_threads() <= threads + SHM_THREADS and recorder.num_fds() <= fds + SHM_FDS

    record("leak0", "succeeded")
    threads, fds, rss = recorder.num_threads(), recorder.num_fds(), recorder.memory_info().rss
    for i in range(1, 31):
        lingering = i % 5 == 0  # the next job starts before this one's linger time is over
        record(f"leak{i}", ("succeeded", "failed", "cancelled")[i % 3], wait=not lingering)
        if lingering:
            record(f"leak{i}b", "succeeded")  # its first event closes leak{i} at once
            finished_recording(directory / CELL / f"leak{i}.rrd")
        wait_until(back_to_baseline, f"{threads} threads and {fds} descriptors (within Zenoh's) after job {i}", 10.0)
    grown_mb = (recorder.memory_info().rss - rss) / 1e6
    assert grown_mb < 20, f"the recorder grew by {grown_mb:.0f} MB over 36 recordings"
