"""Perception on the bus.

- `perception/scan` (ScanRequest -> ShelfState): capture one frame from the wrist camera where the arm
  is now, update the requested rows from it, answer with the whole shelf state. The executive moves the
  arm to the view pose of those rows first; perception never moves the arm.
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

Settings: `schemas.settings.PerceptionSettings` (the color dictionary, the slot tolerance, the drift threshold).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from schemas import endpoints
from schemas.arm import CameraFrame, CaptureRequest
from schemas.calibration import BoardObservation, BoardRequest, CalibrationSolveReply, CalibrationSolveRequest
from schemas.perception import (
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

    def capture(depth: bool) -> CameraFrame:
        """A frame from the wrist camera; a frame that does not arrive is asked for again (a driver drops one
        now and then), up to CAPTURE_ATTEMPTS times."""
        for attempt in range(1, CAPTURE_ATTEMPTS + 1):
            try:
                return node.ask(endpoints.camera_capture, CaptureRequest(depth=depth))
            except RequestFailed as exc:
                if attempt == CAPTURE_ATTEMPTS or exc.kind not in ("timeout", "unavailable"):
                    raise ServiceError("unavailable", f"camera capture failed ({attempt} attempt(s)): {exc}") from exc
                node.log.warning("capture %d/%d failed (%s): asking again", attempt, CAPTURE_ATTEMPTS, exc)
        raise AssertionError("unreachable")

    def scan(request: ScanRequest) -> ShelfState:
        bad = [row for row in request.rows if not 0 <= row < cell.shelf.rows]
        if bad:
            raise ServiceError("invalid_request", f"rows {bad} outside 0..{cell.shelf.rows - 1}")
        frame = capture(depth=True)
        try:
            result, row_scan = perception.process(frame, request.rows)
        except ValueError as exc:  # a frame that does not fit the pipeline (no depth, wrong size)
            raise ServiceError("bad_frame", str(exc)) from exc
        detections.put(Detections(frame_id=frame.frame_id, sim_time=frame.sim_time, detections=result.detections))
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
            return tracker.state()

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
        frame = capture(depth=False)
        try:
            observation = observe_board(frame, cell.calibration_board)
        except ValueError as exc:
            raise ServiceError("bad_frame", str(exc)) from exc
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
