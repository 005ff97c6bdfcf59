"""Perception on the bus.

- `perception/scan` (ScanRequest -> ShelfState): capture one frame from the wrist camera where the arm
  is now, update the requested rows from it, answer with the whole shelf state. The executive moves the
  arm to the view pose of those rows first; perception never moves the arm. The camera's pose is the
  arm's at the frame's stamp: perception follows `arm/state` and interpolates it there (arm_match.py).
- `perception/detections` (Detections) and `perception/masks` (SegmentationMasks): published for
  every frame a scan processed.
- `perception/shelf` (ShelfQuery -> ShelfState): the latest state, without capturing.
- `perception/board` (BoardRequest -> BoardObservation): capture a frame and find the calibration board
  in it; every observation is also published on `perception/board_observations` (for the recorder).
- `perception/calibration/solve` (CalibrationSolveRequest -> CalibrationSolveReply): the hand-eye
  calibration of the camera mount from board observations.
- `perception/frame` (RowFrameRequest -> RowFrameReply): the latest frame a scan captured of a row, with
  its detections drawn on it (overlay.py), as JPEG: what the operator console shows.

The camera mount is cell.yaml's or the calibration's in force (`sonrt.calibration.MountFollower`),
replaced without a restart when the executive announces a new one.

A frame whose predicted motion blur (services/perception/blur.py) is over the setting is not used: the
next is taken. A scan's and a board view's reply carry the robot time of their captures (`capture_s`: each
frame's period).

Settings: `schemas.settings.PerceptionSettings` (the color dictionary, the slot tolerance, the drift
threshold, the largest blur).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from schemas import endpoints
from schemas.arm import CameraFrame, CaptureRequest
from schemas.calibration import BoardObservation, BoardRequest, CalibrationSolveReply, CalibrationSolveRequest
from schemas.perception import (
    ArmMatch,
    Detection,
    Detections,
    RowFrameReply,
    RowFrameRequest,
    ScanRequest,
    SegmentationMasks,
    ShelfQuery,
    ShelfState,
)
from schemas.settings import PerceptionSettings
from services.perception.arm_match import ArmHistory, NoMatch
from services.perception.blur import frame_blur_px
from services.perception.calibration import observe_board, solve_calibration
from services.perception.handeye import CalibrationError
from services.perception.overlay import draw_detections, encode_jpeg
from services.perception.pipeline import Perception, frame_arrays
from services.perception.segmentation import load_color_dictionary
from services.perception.slots import ShelfTracker
from sonrt.bus import RequestFailed, ServiceError
from sonrt.calibration import MountFollower
from sonrt.config import load_cell_config

CAPTURE_ATTEMPTS = 3
BLURRED_FRAMES = 3  # frames taken on the move in a row before a scan gives up (the arm is not holding still)
ARM_STATE_WAIT_S = 0.5  # for the arm's first state after a frame's stamp (its stream: 50 Hz or more)


@dataclass(frozen=True)
class Capture:
    frame: CameraFrame
    matched: ArmMatch | None  # the arm's state at the frame's stamp
    robot_s: float  # the frame periods of every frame taken for it


@dataclass
class RowFrame:
    """A row's latest frame as a scan saw it; drawn and encoded when first asked for, then kept."""

    frame_id: int
    sim_time: float
    rgb: np.ndarray
    masks: dict[str, np.ndarray]
    detections: list[Detection]
    jpeg: bytes | None = None


def setup(node) -> None:
    cell, settings = load_cell_config(), PerceptionSettings()
    perception = Perception(cell, load_color_dictionary(settings.colors), tolerance=settings.slot_tolerance_m)
    tracker = ShelfTracker(cell, settings.drift_threshold_mm / 1e3)
    lock = threading.Lock()  # scan and shelf queries run on different worker threads
    detections = node.publisher(endpoints.perception_detections)
    masks = node.publisher(endpoints.perception_masks)
    board_observations = node.publisher(endpoints.perception_board_observations)
    mount = MountFollower(node, cell.camera, perception.set_camera)
    perception.set_camera(mount.camera)
    frames: dict[int, RowFrame] = {}  # row -> its latest frame, under `lock`

    arm = ArmHistory()
    node.subscribe(endpoints.arm_state, arm.add)

    def take_frame(depth: bool) -> CameraFrame:
        """A frame from the wrist camera; one that does not arrive is asked for again (a driver drops one now
        and then), up to CAPTURE_ATTEMPTS times."""
        for attempt in range(1, CAPTURE_ATTEMPTS + 1):
            try:
                return node.ask(endpoints.camera_capture, CaptureRequest(depth=depth))
            except RequestFailed as exc:
                if attempt == CAPTURE_ATTEMPTS or exc.kind not in ("timeout", "unavailable"):
                    raise ServiceError("unavailable", f"camera capture failed ({attempt} attempt(s)): {exc}") from exc
                node.log.warning("capture %d/%d failed (%s): asking again", attempt, CAPTURE_ATTEMPTS, exc)
        raise AssertionError("unreachable: the last attempt returns or raises")

    def matched_state(frame: CameraFrame) -> ArmMatch | None:
        """The arm's state matched to the frame's stamp (None for a frame without one: its own q stands)."""
        if frame.stamp is None:
            return None
        try:
            return arm.match(frame.stamp, wait_s=ARM_STATE_WAIT_S)
        except NoMatch as exc:
            node.log.warning("frame %d: no arm state to match: %s", frame.frame_id, exc)
            raise ServiceError("unavailable", f"the arm's state at the frame's time is not known: {exc}") from exc

    def capture(depth: bool) -> Capture:
        """A sharp frame and the arm's state at it. A frame whose predicted motion blur is over the setting
        (the arm moving) is not used: the next is taken, up to BLURRED_FRAMES. Each frame taken costs its
        frame period of robot time."""
        robot_s = 0.0
        for _ in range(BLURRED_FRAMES):
            frame = take_frame(depth)
            robot_s += frame.frame_period_s
            matched = matched_state(frame)
            blur = frame_blur_px(frame, matched, perception.camera_pose, cell.camera.depth_min)
            if blur is None or blur <= settings.max_blur_px:
                return Capture(frame, matched, robot_s)
            node.log.warning(
                "frame %d: predicted motion blur %.1f px, over %g px: taking the next",
                frame.frame_id,
                blur,
                settings.max_blur_px,
            )
        raise ServiceError("bad_frame", f"{BLURRED_FRAMES} frames in a row were blurred by the camera's motion")

    def scan(request: ScanRequest) -> ShelfState:
        bad = [row for row in request.rows if not 0 <= row < cell.shelf.rows]
        if bad:
            raise ServiceError("invalid_request", f"rows {bad} outside 0..{cell.shelf.rows - 1}")
        taken = capture(depth=True)
        frame, matched = taken.frame, taken.matched
        try:
            result, row_scan = perception.process(frame, request.rows, matched.q if matched else None)
        except ValueError as exc:  # a frame that does not fit the pipeline (no depth, wrong size)
            raise ServiceError("bad_frame", str(exc)) from exc
        detections.put(
            Detections(
                frame_id=frame.frame_id, sim_time=frame.sim_time, detections=result.detections, arm_match=matched
            )
        )
        masks.put(
            SegmentationMasks(
                frame_id=frame.frame_id,
                sim_time=frame.sim_time,
                width=frame.intrinsics.width,
                height=frame.intrinsics.height,
                classes=list(perception.colors.classes),
                labels=result.segmentation.label_image().tobytes(),
            )
        )
        rgb, _ = frame_arrays(frame)
        seen = RowFrame(frame.frame_id, frame.sim_time, rgb, result.segmentation.masks, result.detections)
        with lock:
            tracker.update(row_scan, frame.frame_id)
            frames.update({row: seen for row in request.rows})
            return tracker.state().model_copy(update={"capture_s": taken.robot_s})

    def row_frame(request: RowFrameRequest) -> RowFrameReply:
        if not request.row < cell.shelf.rows:
            raise ServiceError("invalid_request", f"row {request.row} outside 0..{cell.shelf.rows - 1}")
        with lock:
            seen = frames.get(request.row)
        if seen is None:
            return RowFrameReply(row=request.row, seen=False)
        if seen.jpeg is None:  # drawn outside the lock: a scan need not wait for it (a race only draws twice)
            seen.jpeg = encode_jpeg(draw_detections(seen.rgb, seen.masks, seen.detections, perception.colors))
        height, width = seen.rgb.shape[:2]
        return RowFrameReply(
            row=request.row,
            seen=True,
            frame_id=seen.frame_id,
            sim_time=seen.sim_time,
            width=width,
            height=height,
            image=seen.jpeg,
            detections=seen.detections,
        )

    def shelf(_: ShelfQuery) -> ShelfState:
        with lock:
            return tracker.state()

    def board(_: BoardRequest) -> BoardObservation:
        if cell.calibration_board is None:
            raise ServiceError("invalid_request", "the cell config has no calibration_board")
        taken = capture(depth=False)
        matched = taken.matched
        try:
            observation = observe_board(taken.frame, cell.calibration_board, matched.q if matched else None)
        except ValueError as exc:
            raise ServiceError("bad_frame", str(exc)) from exc
        observation = observation.model_copy(update={"capture_s": taken.robot_s})
        board_observations.put(observation)
        return observation

    def solve(request: CalibrationSolveRequest) -> CalibrationSolveReply:
        if cell.calibration_board is None:
            raise ServiceError("invalid_request", "the cell config has no calibration_board")
        camera = mount.camera
        try:
            return solve_calibration(
                request, perception.camera_pose, camera.mount_frame, cell.calibration_board, camera
            )
        except CalibrationError as exc:
            raise ServiceError("calibration_failed", str(exc)) from exc

    node.serve(endpoints.perception_scan, scan)
    node.serve(endpoints.perception_shelf, shelf)
    node.serve(endpoints.perception_board, board)
    node.serve(endpoints.perception_calibration_solve, solve)
    node.serve(endpoints.perception_frame, row_frame)
