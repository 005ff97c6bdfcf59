"""A job's recording as the recorder builds it from the bus's messages: opened by the job's first event,
closed by its last, one file per job, nothing recorded between jobs."""

from __future__ import annotations

import pytest

from services.perception.geometry import CameraPose
from services.recorder import rerun_log as paths
from services.recorder.recorder import CellRecorder, RecorderSettings
from services.recorder.robot_meshes import RobotMeshes
from tests.services.recorder.conftest import job_events, read_recording

PHASES = ["queued", "scanning", "planning", "final_verification", "succeeded"]


@pytest.fixture(scope="module")
def robot():
    return RobotMeshes()


@pytest.fixture(scope="module")
def camera_pose(cell):
    return CameraPose(cell.camera)


@pytest.fixture
def recorder(tmp_path, cell, robot, camera_pose):
    settings = RecorderSettings(directory=tmp_path / "recordings")
    recorder = CellRecorder(cell, settings, robot=robot, camera_pose=camera_pose)
    yield recorder
    recorder.close()


def replay(recorder: CellRecorder, scanned, events) -> None:
    """The scan's messages in the order the bus delivers them, between the job's first and last event."""
    first, *middle, last = events
    recorder.on_event(first)
    for trajectory, frame, detections, masks in zip(
        scanned.trajectories, scanned.frames, scanned.detections, scanned.masks
    ):
        recorder.on_trajectory(trajectory)
        for state in scanned.states:
            if frame.sim_time - trajectory.samples[-1].t - 0.1 <= state.sim_time <= frame.sim_time:
                recorder.on_arm_state(state)
        recorder.on_camera_frame(frame)
        recorder.on_detections(detections)
        recorder.on_masks(masks)
    recorder.on_shelf_state(scanned.shelf)
    for event in middle:
        recorder.on_event(event)
    assert recorder.on_event(last) is not None


def test_a_job_is_one_recording_with_every_frame_and_the_blueprint(recorder, scanned, tmp_path):
    replay(recorder, scanned, job_events("job1", PHASES))
    assert recorder.active_job is None
    path = tmp_path / "recordings" / "job1.rrd"
    recording = read_recording(path)
    assert recording.recording_id == "job1"
    assert recording.blueprints == 1
    frames = len(scanned.frames)
    for entity in (paths.RGB, paths.DEPTH, paths.CAMERA, paths.DETECTIONS_2D, paths.DETECTIONS_3D, paths.SEGMENTATION):
        assert recording.rows(entity) == frames, entity
    assert recording.rows(paths.PLANNED_PATH) == len(scanned.trajectories)
    assert recording.rows(paths.SHELF_PERCEIVED) == 1
    texts = [t[0] for t in recording.entities[paths.JOB_LOG].columns["TextLog:text"]]
    assert texts[0] == "queued -> scanning [running]: queued done"
    assert texts[-1] == "final_verification -> succeeded [succeeded]: final_verification done"
    assert recording.rows(paths.EXECUTED_PATH) > 10


def test_the_robot_is_posed_at_20_hz_of_sim_time_and_plotted_at_every_state(recorder, scanned, tmp_path):
    events = job_events("job2", PHASES)
    recorder.on_event(events[0])
    states = [s for s in scanned.states if s.sim_time <= 1.0]
    for state in states:
        recorder.on_arm_state(state)
    for event in events[1:]:
        recorder.on_event(event)
    recording = read_recording(tmp_path / "recordings" / "job2.rrd")
    assert recording.rows(paths.JOINT_PLOT) == len(states)
    span = states[-1].sim_time - states[0].sim_time
    assert recording.rows(f"{paths.ROBOT}/panda_hand_0") == pytest.approx(span / 0.05 + 1, abs=1)


def test_messages_between_jobs_are_not_recorded_and_each_job_gets_its_own_file(recorder, scanned, tmp_path):
    recorder.on_camera_frame(scanned.frames[0])  # no job yet
    first = job_events("first", PHASES)
    recorder.on_event(first[0])
    recorder.on_camera_frame(scanned.frames[0])
    for event in first[1:]:
        recorder.on_event(event)
    recorder.on_camera_frame(scanned.frames[1])  # between jobs
    second = job_events("second", ["queued", "scanning", "cancelled"])
    recorder.on_event(second[0])
    recorder.on_camera_frame(scanned.frames[1])
    recorder.on_event(second[1])
    recorder.on_event(first[-1])  # a late duplicate of an ended job's event reopens nothing
    assert recorder.active_job is None
    directory = tmp_path / "recordings"
    assert sorted(p.name for p in directory.iterdir()) == ["first.rrd", "second.rrd"]
    assert read_recording(directory / "first.rrd").rows(paths.RGB) == 1
    assert read_recording(directory / "second.rrd").rows(paths.RGB) == 1


def test_a_job_that_starts_before_the_last_one_ended_closes_that_recording(recorder, tmp_path):
    recorder.on_event(job_events("lost", PHASES)[0])
    recorder.on_event(job_events("next", PHASES)[0])
    assert recorder.active_job == "next"
    assert read_recording(tmp_path / "recordings" / "lost.rrd").rows(paths.JOB_LOG) == 1


def test_a_job_id_that_is_not_a_plain_name_records_nothing(recorder, tmp_path):
    (event,) = job_events("../escape", ["queued", "scanning"])
    with pytest.raises(ValueError, match="invalid job id"):
        recorder.on_event(event)
    assert recorder.active_job is None
    assert not (tmp_path / "escape.rrd").exists()
