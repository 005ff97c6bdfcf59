"""One rerun recording per job, fed with the cell's bus messages (no bus in here: service.py wires it).

A job's recording opens at the first event of a job the recorder has not seen ending. Its terminal
event does not close it at once: Zenoh delivers different keys on different threads, so a frame
published before that event may arrive after it. The recording stays open `linger_s` longer (or
until the next job starts), then closes. Messages that arrive while no job runs are not recorded,
except that the latest sim time is kept: job events carry wall time only, so they are placed on the
sim-time timeline at the last arm state's time.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun_bindings

from schemas.arm import ArmState, CameraFrame, JointTrajectory
from schemas.calibration import BoardObservation
from schemas.config import CameraConfig, CellConfig
from schemas.executive import TERMINAL_STATES, JobEvent
from schemas.perception import Detections, SegmentationMasks, ShelfState
from schemas.settings import RecorderSettings
from services.recorder import rerun_log
from services.recorder.blueprint import default_blueprint
from services.recorder.robot_meshes import RobotMeshes
from sonrt.camera import CameraPose
from sonrt.recordings import in_progress, recording_path

APPLICATION_ID = "sonrt"
PATH_STEP_M = 0.002  # the executed path gets a new point once the hand has moved this far
MAX_PATH_POINTS = 5000
# The planned path is drawn through every fifth sample (and the last): motion's 4 ms samples put points
# under 2 mm apart at the hand, finer than the line's width; each point costs a forward kinematics.
PLANNED_PATH_STRIDE = 5
FLUSH_TIMEOUT_S = 10.0
STATES_PER_BATCH = 50  # half a second of sim time: what a live viewer lags behind at most
VIEWER_PORT = 9876  # rerun's default, where a viewer URL names none
VIEWER_CONNECT_TIMEOUT_S = 0.5
FINISHED_JOBS_KEPT = 1000  # ended jobs whose late events are ignored (late by a linger time, not by 1000 jobs)

log = logging.getLogger("sonrt.recorder")


class JobRecording:
    """The recording of one job: its stream (file, and a viewer if one is configured) and the hand's path."""

    def __init__(self, job_id: str, path: Path, cell: CellConfig, robot: RobotMeshes, settings: RecorderSettings):
        self.job_id = job_id
        self.path = path
        self.frames = 0
        self._cell = cell
        self._robot = robot
        self._pose_period_s = settings.pose_period_s
        self._last_pose_time: float | None = None
        self._hand_path: list[np.ndarray] = []
        self.arm_refused: str | None = None  # why the arm's model is not the config's robot: it is not drawn
        # 100 Hz states are sent in batches (columns); the robot's poses with them
        self._states: list[ArmState] = []
        self._pose_times: list[float] = []
        self._poses: list[list] = []
        path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = open_stream(job_id, in_progress(path), settings.rerun_connect)
        self.rec.send_recording_name(f"job {job_id}")
        rerun_log.log_scene(self.rec, cell, robot)

    def arm_state(self, state: ArmState) -> None:
        self._states.append(state)
        last = self._pose_times[-1] if self._pose_times else self._last_pose_time
        due = last is None or state.sim_time < last or state.sim_time - last >= self._pose_period_s
        if due and self.arm_refused is None:
            link_poses, hand = self._robot.pose(state.q, state.gripper_width)
            self._pose_times.append(state.sim_time)
            self._poses.append(link_poses)
            if not self._hand_path or np.linalg.norm(hand - self._hand_path[-1]) >= PATH_STEP_M:
                self._hand_path = [*self._hand_path[-(MAX_PATH_POINTS - 1) :], hand]
        if len(self._states) >= STATES_PER_BATCH:
            self.flush()

    def refuse_arm(self, problem: str, sim_time: float) -> None:
        """Draw the arm no more, and say why (its poses would be another robot's)."""
        if self.arm_refused != problem:
            self.arm_refused = problem
            rerun_log.log_arm_model_refused(self.rec, problem, sim_time)

    def flush(self) -> None:
        """Send the buffered states and poses, and the hand's path so far."""
        if not self._states:
            return
        rerun_log.log_arm_states(self.rec, self._states)
        rerun_log.log_robot_poses(self.rec, self._pose_times, self._poses)
        if self._pose_times:
            self._last_pose_time = self._pose_times[-1]
            if len(self._hand_path) >= 2:
                rerun_log.log_executed_path(self.rec, self._hand_path, self._pose_times[-1])
        self._states, self._pose_times, self._poses = [], [], []

    def camera_frame(self, frame: CameraFrame, camera_pose: CameraPose) -> None:
        rerun_log.log_camera_frame(self.rec, frame, camera_pose.base_from_camera(frame.q))
        self.frames += 1

    def board_observation(self, observation: BoardObservation, camera_pose: CameraPose) -> None:
        rerun_log.log_board_observation(self.rec, observation, camera_pose.base_from_camera(observation.q))

    def detections(self, detections: Detections) -> None:
        rerun_log.log_detections(self.rec, detections, self._cell)

    def masks(self, masks: SegmentationMasks) -> None:
        rerun_log.log_masks(self.rec, masks, self._cell)

    def trajectory(self, trajectory: JointTrajectory, sim_time: float) -> None:
        self.flush()  # the path so far belongs to the previous trajectory
        samples = trajectory.samples
        drawn = [*samples[:-1:PLANNED_PATH_STRIDE], samples[-1]]
        hand_path = [self._robot.tool_position(sample.q) for sample in drawn]
        rerun_log.log_planned_trajectory(self.rec, trajectory, hand_path, sim_time)
        self._hand_path = self._hand_path[-1:]  # the executed path starts again where the hand is

    def shelf_state(self, shelf: ShelfState, sim_time: float) -> None:
        rerun_log.log_shelf_state(self.rec, shelf, self._cell, sim_time)

    def event(self, event: JobEvent, sim_time: float) -> None:
        rerun_log.log_job_event(self.rec, event, sim_time)

    def close(self) -> None:
        self.flush()
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:  # the viewer is unreachable: the file is written all the same
            log.warning("job %s: streaming to the viewer failed: %s", self.job_id, exc)
        finally:
            self.rec.disconnect()  # finishes the file (footer) and drops the viewer connection
            in_progress(self.path).replace(self.path)
            release_stream(self)


def open_stream(job_id: str, path: Path, viewer_url: str | None) -> rr.RecordingStream:
    """A job's stream to its file, and to the viewer when one is configured and listening."""
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=job_id)
    sinks: list = [rr.FileSink(str(path))]
    if viewer_url and viewer_listening(viewer_url):
        sinks.append(rr.GrpcSink(viewer_url))
    elif viewer_url:
        # A stream to a viewer that is gone costs its flush timeout at the close, and while it is open
        # no closed stream can be released (release_stream sweeps after flushing every stream).
        log.warning("job %s: the viewer at %s does not answer; recording to the file only", job_id, viewer_url)
    with default_blueprint(APPLICATION_ID) as blueprint:
        rerun_bindings.set_sinks(sinks, default_blueprint=blueprint, recording=stream.to_native())
    return stream


def viewer_listening(url: str) -> bool:
    address = urlsplit(url)
    try:
        socket.create_connection((address.hostname, address.port or VIEWER_PORT), VIEWER_CONNECT_TIMEOUT_S).close()
    except OSError:
        return False
    return True


def release_stream(job: JobRecording) -> None:
    """Drop a closed job's stream for good. The SDK keeps every stream, with its batcher and sender
    threads, until a sweep drops the ones nothing refers to: a RecordingStream's `__del__` only disconnects
    (rerun#2116; `rr.init()` sweeps, a process that makes its own streams must). Without this the recorder
    kept two of its four leaked threads per job and 2 to 5 MB (the blueprint stream held the other two)."""
    del job.rec
    try:  # the sweep flushes every stream first, other cells' open ones too
        rerun_bindings.flush_and_cleanup_orphaned_recordings()
    except RuntimeError as exc:  # an open stream's viewer went away: released at a later close
        log.warning("closed recordings are kept until an open recording's viewer answers again: %s", exc)


class CellRecorder:
    """Routes the cell's messages to the running job's recording. Thread-safe: subscribers call it
    from their own threads, and rerun's current time is per thread, so one lock orders it all.
    Call `expire()` now and then (the service does, twice a second) to close a finished job's
    recording once its linger time is over."""

    def __init__(
        self,
        cell: CellConfig,
        directory: Path,
        settings: RecorderSettings | None = None,
        robot: RobotMeshes | None = None,
        camera_pose: CameraPose | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.cell = cell
        self.directory = directory
        self.settings = settings or RecorderSettings.model_construct()  # the defaults, not the environment
        self._robot = robot or RobotMeshes()
        self._camera_pose = camera_pose or CameraPose(cell.camera)
        self._clock = clock
        self._lock = threading.Lock()
        self._job: JobRecording | None = None
        self._ended_at: float | None = None  # when the open recording's job ended (it lingers)
        self._arm_refused: str | None = None  # the latest verdict on the arm's model (on_arm_model)
        self._finished: dict[str, None] = {}  # the last FINISHED_JOBS_KEPT ended jobs, oldest first
        self.sim_time = 0.0

    @property
    def active_job(self) -> str | None:
        """The job whose recording is open (also while it lingers after the job ended)."""
        with self._lock:
            self._expire()
            return self._job.job_id if self._job is not None else None

    def on_event(self, event: JobEvent) -> None:
        with self._lock:
            self._expire()
            if event.job_id in self._finished:
                return
            if self._job is not None and self._job.job_id != event.job_id:
                if self._ended_at is None:  # a job whose end we missed (executive restarted)
                    log.warning("job %s started before job %s ended", event.job_id, self._job.job_id)
                self._close()
            if self._job is None:
                path = recording_path(event.job_id, self.directory)
                self._job = JobRecording(event.job_id, path, self.cell, self._robot, self.settings)
                if self._arm_refused is not None:
                    self._job.refuse_arm(self._arm_refused, self.sim_time)
                log.info("recording job %s to %s", event.job_id, path)
            self._job.event(event, self.sim_time)
            if event.state in TERMINAL_STATES:
                self._finish(event.job_id)
                self._ended_at = self._clock()

    def expire(self) -> Path | None:
        """Close the recording of an ended job whose linger time is over; returns its path then."""
        with self._lock:
            return self._expire()

    def _expire(self) -> Path | None:
        if self._ended_at is not None and self._clock() - self._ended_at >= self.settings.linger_s:
            return self._close()
        return None

    def _to_job(self, record: Callable[[JobRecording], None]) -> None:
        """Hand a message to the open recording; between jobs it is not recorded."""
        with self._lock:
            self._expire()
            if self._job is not None:
                record(self._job)

    def on_arm_state(self, state: ArmState) -> None:
        with self._lock:
            self.sim_time = state.sim_time
        self._to_job(lambda job: job.arm_state(state))

    def on_camera_frame(self, frame: CameraFrame) -> None:
        self._to_job(lambda job: job.camera_frame(frame, self._camera_pose))

    def on_board_observation(self, observation: BoardObservation) -> None:
        self._to_job(lambda job: job.board_observation(observation, self._camera_pose))

    def set_camera(self, camera: CameraConfig) -> None:
        """A new camera mount (calibration) for the camera poses logged from now on."""
        self._camera_pose = CameraPose(camera, self._camera_pose.arm)

    def on_detections(self, detections: Detections) -> None:
        self._to_job(lambda job: job.detections(detections))

    def on_masks(self, masks: SegmentationMasks) -> None:
        self._to_job(lambda job: job.masks(masks))

    def on_trajectory(self, trajectory: JointTrajectory) -> None:
        self._to_job(lambda job: job.trajectory(trajectory, self.sim_time))

    def on_arm_model(self, problem: str | None) -> None:
        """The verdict on the arm's model (None: the config's robot); a refused one is not drawn."""
        with self._lock:
            self._arm_refused = problem
        if problem is not None:
            self._to_job(lambda job: job.refuse_arm(problem, self.sim_time))

    def on_shelf_state(self, shelf: ShelfState) -> None:
        self._to_job(lambda job: job.shelf_state(shelf, self.sim_time))

    def _close(self) -> Path:
        job = self._job
        assert job is not None
        self._job, self._ended_at = None, None
        self._finish(job.job_id)
        job.close()
        log.info("job %s: recording closed, %d camera frames, %s", job.job_id, job.frames, job.path)
        return job.path

    def _finish(self, job_id: str) -> None:
        self._finished[job_id] = None
        if len(self._finished) > FINISHED_JOBS_KEPT:
            del self._finished[next(iter(self._finished))]

    def close(self) -> Path | None:
        """Finish the open recording, if any (the service stops)."""
        with self._lock:
            return self._close() if self._job is not None else None
