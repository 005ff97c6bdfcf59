"""A job's recording as the recorder builds it from the bus's messages: opened by the job's first event,
closed a linger time after its last, one file per job, nothing recorded between jobs."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import psutil
import pytest

from schemas.settings import RecorderSettings
from services.recorder import rerun_log as paths
from services.recorder.recorder import CellRecorder
from services.recorder.robot_meshes import RobotMeshes
from sonrt.camera import CameraPose
from sonrt.recordings import in_progress
from tests.conftest import free_tcp_endpoint
from tests.services.recorder.conftest import job_events, read_recording, wait_until

PHASES = ["queued", "scanning", "planning", "final_verification", "succeeded"]


@pytest.fixture(scope="module")
def robot():
    return RobotMeshes()


@pytest.fixture(scope="module")
def camera_pose(cell):
    return CameraPose(cell.camera)


class Clock:
    """Wall time as the test sets it."""

    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def recorder(tmp_path, cell, robot, camera_pose, clock):
    settings = RecorderSettings(linger_s=2.0)
    recorder = CellRecorder(cell, tmp_path / "recordings", settings, robot=robot, camera_pose=camera_pose, clock=clock)
    yield recorder
    recorder.close()


def end_of_linger(recorder, clock) -> None:
    """The linger time passes: the recording closes, and only then has its final name."""
    path = recorder._job.path
    assert not path.exists() and in_progress(path).is_file()  # a reader never gets half a recording
    clock.now += 2.0
    assert recorder.expire() == path
    assert path.is_file() and not in_progress(path).exists()


def replay(recorder: CellRecorder, scanned, events, clock) -> None:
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
    recorder.on_event(last)
    end_of_linger(recorder, clock)


def test_a_job_is_one_recording_with_every_frame_and_the_blueprint(recorder, scanned, tmp_path, clock):
    replay(recorder, scanned, job_events("job1", PHASES), clock)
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
    (executed,) = recording.entities[paths.EXECUTED_PATH].columns["LineStrips3D:strips"][-1]
    (planned,) = recording.entities[paths.PLANNED_PATH].columns["LineStrips3D:strips"][-1]
    assert len(executed) >= 3
    assert np.linalg.norm(np.subtract(executed[-1], planned[-1])) < 0.01  # the hand got where it was sent


def record_a_second_of_states(recorder, scanned, job_id: str, clock) -> list:
    """A job whose only messages are its events and the arm's first second of states; the states."""
    events = job_events(job_id, PHASES)
    recorder.on_event(events[0])
    states = [s for s in scanned.states if s.sim_time <= 1.0]
    for state in states:
        recorder.on_arm_state(state)
    for event in events[1:]:
        recorder.on_event(event)
    end_of_linger(recorder, clock)
    return states


def test_the_robot_is_posed_at_20_hz_of_sim_time_and_plotted_at_every_state(recorder, scanned, tmp_path, clock):
    states = record_a_second_of_states(recorder, scanned, "job2", clock)
    recording = read_recording(tmp_path / "recordings" / "job2.rrd")
    assert recording.rows(paths.JOINT_PLOT) == len(states)
    span = states[-1].sim_time - states[0].sim_time
    assert recording.rows(f"{paths.ROBOT}/panda_hand_0") == pytest.approx(span / 0.05 + 1, abs=1)


def test_an_arm_whose_model_is_not_the_configs_robot_is_not_drawn_and_the_recording_says_why(
    recorder, scanned, tmp_path, clock
):
    recorder.on_arm_model("its joint 4 turns from -3.0770 to -0.1169 rad, the Panda's from -3.0718 to -0.0698")
    states = record_a_second_of_states(recorder, scanned, "job-refused", clock)
    recording = read_recording(tmp_path / "recordings" / "job-refused.rrd")
    assert recording.rows(paths.JOINT_PLOT) == len(states)  # the joint values are the arm's own: kept
    assert recording.rows(f"{paths.ROBOT}/panda_hand_0") == 0  # posed never: it would be another robot's pose
    texts = [t[0] for t in recording.entities[paths.JOB_LOG].columns["TextLog:text"]]
    assert any(text.startswith("the arm is not drawn: its joint 4") for text in texts), texts


def test_a_frame_that_arrives_after_the_last_event_still_counts_within_the_linger_time(
    recorder, scanned, tmp_path, clock
):
    events = job_events("late", PHASES)
    for event in events:
        recorder.on_event(event)
    clock.now += 1.9
    recorder.on_camera_frame(scanned.frames[0])  # overtaken by the terminal event on the bus
    assert recorder.expire() is None and recorder.active_job == "late"
    clock.now += 0.1
    recorder.on_camera_frame(scanned.frames[1])  # the linger is over: closes first, records nothing
    assert recorder.active_job is None
    assert read_recording(tmp_path / "recordings" / "late.rrd").rows(paths.RGB) == 1


def test_messages_between_jobs_are_not_recorded_and_each_job_gets_its_own_file(recorder, scanned, tmp_path, clock):
    recorder.on_camera_frame(scanned.frames[0])  # no job yet
    first = job_events("first", PHASES)
    recorder.on_event(first[0])
    recorder.on_camera_frame(scanned.frames[0])
    for event in first[1:]:
        recorder.on_event(event)
    end_of_linger(recorder, clock)
    recorder.on_camera_frame(scanned.frames[1])  # between jobs
    second = job_events("second", ["queued", "scanning", "cancelled"])
    recorder.on_event(second[0])
    recorder.on_camera_frame(scanned.frames[1])
    recorder.on_event(second[1])
    recorder.on_event(first[-1])  # a late duplicate of an ended job's event reopens nothing
    third = job_events("third", PHASES)
    recorder.on_event(third[0])  # the next job closes a lingering recording at once
    assert recorder.active_job == "third"
    directory = tmp_path / "recordings"
    assert sorted(p.name for p in directory.iterdir()) == ["first.rrd", "second.rrd", "third.rrd.part"]  # third: open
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


class Receiver:
    """A real rerun gRPC receiver, `rerun --port P --save FILE`: it takes what a viewer would be sent."""

    def __init__(self, saved: Path):
        port = int(free_tcp_endpoint().rsplit(":", 1)[1])
        self.url = f"rerun+http://127.0.0.1:{port}/proxy"
        self.saved = saved
        rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
        self.process = subprocess.Popen(
            [rerun, "--port", str(port), "--save", str(saved)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "RERUN_ANALYTICS": "0"},
            start_new_session=True,  # its own process group: the `rerun` script and the viewer binary it runs
            # Ctrl-C must reach it even when the tests themselves run as a background job (a shell starts
            # those with SIGINT ignored, and an ignored signal stays ignored across exec)
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        for line in self.process.stderr:  # ready once it says it listens
            if "Listening for gRPC connections" in line:
                break
        else:
            raise AssertionError("the rerun receiver did not start")
        # keep reading its log, so a full pipe never blocks it
        threading.Thread(target=self.process.stderr.read, daemon=True).start()

    def stop(self) -> Path:
        """Stop as Ctrl-C does, to the whole process group (the binary finishes the file), and return what it saved."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)
            self.process.wait(timeout=60)  # it flushes the file first: seconds on a loaded 2-core machine
        self.process.stderr.close()
        return self.saved


@pytest.fixture
def receiver(tmp_path):
    receiver = Receiver(tmp_path / "viewer.rrd")
    yield receiver
    receiver.stop()


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiver's --save file is the legacy kind
def test_a_viewer_url_gets_the_same_recording_streamed(tmp_path, cell, robot, camera_pose, scanned, receiver):
    settings = RecorderSettings(rerun_connect=receiver.url, linger_s=0.0)
    recorder = CellRecorder(cell, tmp_path / "recordings", settings, robot=robot, camera_pose=camera_pose)
    events = job_events("live", ["queued", "scanning", "succeeded"])
    recorder.on_event(events[0])
    for frame in scanned.frames:
        recorder.on_camera_frame(frame)
    recorder.on_event(events[1])
    assert recorder.expire() == tmp_path / "recordings" / "live.rrd"
    assert read_recording(tmp_path / "recordings" / "live.rrd").rows(paths.RGB) == len(scanned.frames)
    streamed = read_recording(receiver.stop())
    assert streamed.recording_id == "live"
    assert streamed.rows(paths.RGB) == len(scanned.frames)


def record_jobs(recorder: CellRecorder, frame, count: int, prefix: str = "job") -> None:
    """`count` jobs of one frame each, each recording closed at once (linger 0)."""
    for i in range(count):
        events = job_events(f"{prefix}{i}", ["queued", "scanning", "succeeded"])
        recorder.on_event(events[0])
        recorder.on_camera_frame(frame)
        recorder.on_event(events[1])
        assert recorder.expire() is not None


def test_streaming_to_a_viewer_leaves_no_thread_behind(tmp_path, cell, robot, camera_pose, scanned, receiver):
    recorder = CellRecorder(
        cell, tmp_path, RecorderSettings(rerun_connect=receiver.url, linger_s=0.0), robot, camera_pose
    )
    record_jobs(recorder, scanned.frames[0], 1, prefix="first")
    threads = psutil.Process().num_threads()
    record_jobs(recorder, scanned.frames[0], 10)
    wait_until(lambda: psutil.Process().num_threads() <= threads, f"{threads} threads after ten streamed jobs", 10.0)


def test_a_viewer_that_does_not_answer_costs_a_warning_not_the_recording(
    tmp_path, cell, robot, camera_pose, scanned, caplog
):
    gone = f"rerun+http://{free_tcp_endpoint().removeprefix('tcp/')}/proxy"  # a free port: nothing listens
    recorder = CellRecorder(cell, tmp_path, RecorderSettings(rerun_connect=gone, linger_s=0.0), robot, camera_pose)
    threads = psutil.Process().num_threads()
    record_jobs(recorder, scanned.frames[0], 3)
    assert read_recording(tmp_path / "job2.rrd").rows(paths.RGB) == 1
    assert sum("does not answer; recording to the file only" in r.message for r in caplog.records) == 3
    wait_until(lambda: psutil.Process().num_threads() <= threads, f"{threads} threads after three jobs", 10.0)
