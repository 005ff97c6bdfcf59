"""Perception on the bus.

- `perception/scan` (ScanRequest -> ShelfState): capture one frame from the wrist camera where the arm
  is now, update the requested rows from it, answer with the whole shelf state. The executive moves the
  arm to the view pose of those rows first; perception never moves the arm.
- `perception/detections` (Detections) and `perception/masks` (SegmentationMasks): published for
  every frame a scan processed.
- `perception/shelf` (ShelfQuery -> ShelfState): the latest state, without capturing.

The color dictionary is `services/perception/colors.yaml`, or the file named by SONRT_PERCEPTION_COLORS.
"""

from __future__ import annotations

import os
import threading

from schemas.arm import CameraFrame, CaptureRequest
from schemas.perception import Detections, ScanRequest, SegmentationMasks, ShelfQuery, ShelfState
from services.perception.pipeline import Perception
from services.perception.segmentation import load_color_dictionary
from services.perception.slots import ShelfTracker
from sonrt.bus import RequestFailed, ServiceError
from sonrt.config import load_cell_config

CAPTURE_TIMEOUT_S = 5.0


def setup(node) -> None:
    cell = load_cell_config()
    perception = Perception(cell, load_color_dictionary(os.environ.get("SONRT_PERCEPTION_COLORS")))
    tracker = ShelfTracker(cell)
    lock = threading.Lock()  # scan and shelf queries run on different worker threads
    detections = node.publisher(node.keys.perception_detections, lossless=True)
    masks = node.publisher(node.keys.perception_masks, lossless=True)

    def scan(request: ScanRequest) -> ShelfState:
        bad = [row for row in request.rows if not 0 <= row < cell.shelf.rows]
        if bad:
            raise ServiceError("invalid_request", f"rows {bad} outside 0..{cell.shelf.rows - 1}")
        try:
            frame = node.request(node.keys.camera_capture, CaptureRequest(depth=True), CameraFrame, CAPTURE_TIMEOUT_S)
        except RequestFailed as exc:
            raise ServiceError("unavailable", f"camera capture failed: {exc}") from exc
        try:
            result, row_scan = perception.process(frame, request.rows)
        except ValueError as exc:  # a frame that does not fit the pipeline (no depth, wrong size)
            raise ServiceError("bad_frame", str(exc)) from exc
        detections.put(Detections(frame_id=frame.frame_id, sim_time=frame.sim_time, detections=result.detections))
        masks.put(
            SegmentationMasks(
                frame_id=frame.frame_id, sim_time=frame.sim_time, width=frame.intrinsics.width,
                height=frame.intrinsics.height, classes=list(perception.colors.classes),
                labels=result.segmentation.label_image().tobytes(),
            )
        )
        with lock:
            tracker.update(row_scan, frame.frame_id)
            return tracker.state()

    def shelf(_: ShelfQuery) -> ShelfState:
        with lock:
            return tracker.state()

    node.queryable(node.keys.perception_scan, ScanRequest, scan)
    node.queryable(node.keys.perception_shelf, ShelfQuery, shelf)
