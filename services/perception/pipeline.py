"""One frame in, detections and a row scan out: segmentation + geometry + slot assignment.

Pure: a function of (image, depth, intrinsics, joint state, config). The service wires it to Zenoh.

Where a detection is: the blob's pixel centroid, back-projected at the median depth of the blob's
interior, lands on the book's front face (the camera sees the spine, facing -x, out of the shelf).
The book center is half a book depth further along +x, the shelf's inward direction; that is the
position reported and compared with slot centers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from schemas.arm import CameraFrame, CameraIntrinsics
from schemas.config import CellConfig
from schemas.perception import ColorDictionary, Detection
from services.perception.geometry import CameraPose, back_project, robust_depth, transform_points
from services.perception.segmentation import Segmentation, segment
from services.perception.slots import DEFAULT_TOLERANCE, RowScan, assign_slots, book_size, occupied_without_color
from sonrt.robot_model import ArmModel

SHELF_INWARD = np.array([1.0, 0.0, 0.0])  # the shelf opens towards -x: into the shelf is +x


def frame_arrays(frame: CameraFrame) -> tuple[np.ndarray, np.ndarray | None]:
    """The frame's RGB (H x W x 3 uint8) and depth (H x W float32 m, or None) as arrays (no copy)."""
    k = frame.intrinsics
    rgb = np.frombuffer(frame.rgb, np.uint8).reshape(k.height, k.width, 3)
    depth = None if frame.depth is None else np.frombuffer(frame.depth, np.float32).reshape(k.height, k.width)
    return rgb, depth


@dataclass(frozen=True)
class FrameResult:
    detections: list[Detection]
    segmentation: Segmentation
    base_from_camera: pin.SE3


class Perception:
    def __init__(
        self, cell: CellConfig, colors: ColorDictionary, arm: ArmModel | None = None,
        tolerance: float = DEFAULT_TOLERANCE,
    ):
        self.cell = cell
        self.colors = colors
        self.tolerance = tolerance
        self.camera_pose = CameraPose(cell.camera, arm)

    def detect_at(self, rgb: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, q) -> FrameResult:
        """Detections in a frame captured at joint state `q`."""
        return self.detect(rgb, depth, intrinsics, self.camera_pose.base_from_camera(q))

    def detect(
        self, rgb: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, base_from_camera: pin.SE3
    ) -> FrameResult:
        """Detections in a frame taken from the camera pose `base_from_camera`."""
        if rgb.shape[:2] != (intrinsics.height, intrinsics.width) or depth.shape != rgb.shape[:2]:
            raise ValueError(
                f"image {rgb.shape[:2]} and depth {depth.shape} must both be {intrinsics.height} x {intrinsics.width}"
            )
        seg = segment(rgb, self.colors)
        camera = self.cell.camera
        detections = []
        for blob in seg.blobs:
            z, valid_share = robust_depth(blob.interior_values(depth), camera.depth_min, camera.depth_max)
            if z is None:
                continue  # no depth on this blob: it cannot be localized
            front = transform_points(base_from_camera, back_project(*blob.centroid, z, intrinsics))
            center = front + SHELF_INWARD * book_size(self.cell, blob.cls)[1] / 2
            detections.append(
                Detection(
                    cls=blob.cls,
                    position_base=tuple(float(c) for c in center),
                    pixel=blob.centroid,
                    area=blob.area,
                    confidence=float(np.clip(blob.rectangularity * valid_share, 0.0, 1.0)),
                )
            )
        return FrameResult(detections=detections, segmentation=seg, base_from_camera=base_from_camera)

    def scan_rows(self, result: FrameResult, depth: np.ndarray, intrinsics: CameraIntrinsics, rows: list[int]) -> RowScan:
        for row in rows:
            if not 0 <= row < self.cell.shelf.rows:
                raise ValueError(f"row {row} outside 0..{self.cell.shelf.rows - 1}")
        unknown = occupied_without_color(
            depth, intrinsics, result.base_from_camera, result.segmentation.union_mask(), self.cell, rows,
            min_area=self.colors.min_blob_area,
        )
        return assign_slots(result.detections, self.cell, rows, unknown, self.tolerance)
