"""One frame in, detections and a row scan out: segmentation + geometry + slot assignment.

Pure: a function of (image, depth, intrinsics, joint state, config). The service wires it to Zenoh.

Where a book is. The view poses look down into the shelf at 45-60 degrees, so a book's blob holds
its front face (the spine, facing -x, out of the shelf), its top and one side. Back-projecting the
blob's pixel centroid at its median depth (the paper's method, `centroid_point`) lands somewhere on
that mix of faces: centimeters off, mostly in x and z. Instead every blob pixel is back-projected
into the base frame and the book center is read off the point cloud of an upright box:
  x: the front face is the nearest plane (a low quantile of x over the blob's interior, away from
     edges where depth may belong to the board in front), plus half the book depth;
  y: the middle of the cloud's extent along the row (front, top and side faces span it alike);
  z: the top of the cloud (the top face, or the top edge of the spine) minus half the book height;
     when the image border cuts the book's top off (a view of the row below sees only the feet of the
     books above), the bottom of the cloud plus half the height instead.
Points past the book's back (seen around its edges) are dropped first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from schemas.arm import CameraFrame, CameraIntrinsics
from schemas.config import CellConfig
from schemas.perception import ColorDictionary, Detection
from services.perception.geometry import CameraPose, back_project, robust_depth, transform_points
from services.perception.segmentation import Blob, Segmentation, segment
from services.perception.slots import DEFAULT_TOLERANCE, RowScan, assign_slots, book_size, occupied_without_color
from sonrt.robot_model import ArmModel

MIN_POINTS = 20  # valid depth pixels a blob needs to be localized
FRONT_QUANTILE = 0.05  # of x over the interior: the front face, robust to depth noise
EXTENT_QUANTILE = 0.002  # trimmed from each end of the y and z extents: single stray pixels


def blob_points(
    blob: Blob, depth: np.ndarray, k: CameraIntrinsics, base_from_camera: pin.SE3,
    depth_min: float, depth_max: float, interior: bool = False,
) -> np.ndarray:
    """The blob's pixels (or its interior's) with valid depth, back-projected into the base frame, (N, 3)."""
    us, vs = blob.pixels(interior)
    z = depth[vs, us]
    valid = (z >= depth_min) & (z <= depth_max)  # 0 marks a hole
    return transform_points(base_from_camera, back_project(us[valid], vs[valid], z[valid], k))


def book_center(
    interior: np.ndarray, points: np.ndarray, size: tuple[float, float, float], top_cut_off: bool = False
) -> np.ndarray:
    """Center of an upright book (thickness, depth, height = `size`) whose front faces -x, from the
    base-frame points of its blob's interior and of the whole blob."""
    _, book_depth, height = size
    x_front = float(np.quantile(interior[:, 0], FRONT_QUANTILE))
    on_book = points[(points[:, 0] >= x_front - 0.005) & (points[:, 0] <= x_front + book_depth + 0.005)]
    if len(on_book) < MIN_POINTS:
        on_book = interior
    y_low, y_high = np.quantile(on_book[:, 1], [EXTENT_QUANTILE, 1 - EXTENT_QUANTILE])
    if top_cut_off:
        z = float(np.quantile(on_book[:, 2], EXTENT_QUANTILE)) + height / 2
    else:
        z = float(np.quantile(on_book[:, 2], 1 - EXTENT_QUANTILE)) - height / 2
    return np.array([x_front + book_depth / 2, (y_low + y_high) / 2, z])


def top_cut_off(blob: Blob, image_height: int, base_from_camera: pin.SE3) -> bool:
    """Does the image border cut off the top of what the blob shows? True when the blob touches the
    image edge that points up in the world (the top edge for an upright camera)."""
    image_up_is_top = base_from_camera.rotation[2, 1] < 0  # the image's v axis points down in the world
    _, y, _, h = blob.bbox
    return y == 0 if image_up_is_top else y + h == image_height


def centroid_point(
    blob: Blob, depth: np.ndarray, k: CameraIntrinsics, base_from_camera: pin.SE3, depth_min: float, depth_max: float
) -> np.ndarray | None:
    """The paper's estimate: the pixel centroid back-projected at the median interior depth (a point
    on whatever faces the blob shows; kept to measure against `book_center`)."""
    z, _ = robust_depth(blob.values(depth, interior=True), depth_min, depth_max)
    if z is None:
        return None
    return transform_points(base_from_camera, back_project(*blob.centroid, z, k))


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
        detections = [d for d in (self._locate(b, depth, intrinsics, base_from_camera) for b in seg.blobs) if d]
        return FrameResult(detections=detections, segmentation=seg, base_from_camera=base_from_camera)

    def _locate(
        self, blob: Blob, depth: np.ndarray, intrinsics: CameraIntrinsics, base_from_camera: pin.SE3
    ) -> Detection | None:
        camera = self.cell.camera
        size = book_size(self.cell, blob.cls)
        interior = blob_points(blob, depth, intrinsics, base_from_camera, camera.depth_min, camera.depth_max, True)
        points = blob_points(blob, depth, intrinsics, base_from_camera, camera.depth_min, camera.depth_max)
        if len(interior) < MIN_POINTS:
            return None  # (almost) no depth on this blob: it cannot be localized
        cut = top_cut_off(blob, depth.shape[0], base_from_camera)
        center = book_center(interior, points, size, cut)
        valid_share = len(interior) / int(blob.interior.sum())
        return Detection(
            cls=blob.cls,
            position_base=tuple(float(c) for c in center),
            pixel=blob.centroid,
            area=blob.area,
            confidence=float(np.clip(blob.rectangularity * valid_share, 0.0, 1.0)),
        )

    def scan_rows(self, result: FrameResult, depth: np.ndarray, intrinsics: CameraIntrinsics, rows: list[int]) -> RowScan:
        for row in rows:
            if not 0 <= row < self.cell.shelf.rows:
                raise ValueError(f"row {row} outside 0..{self.cell.shelf.rows - 1}")
        unknown = occupied_without_color(
            depth, intrinsics, result.base_from_camera, result.segmentation.union_mask(), self.cell, rows,
            min_area=self.colors.min_blob_area,
        )
        return assign_slots(result.detections, self.cell, rows, unknown, self.tolerance)

    def process(self, frame: CameraFrame, rows: list[int]) -> tuple[FrameResult, RowScan]:
        """Detections in a camera frame, and the scan of `rows` they give."""
        rgb, depth = frame_arrays(frame)
        if depth is None:
            raise ValueError("the frame has no depth image: books cannot be localized")
        result = self.detect_at(rgb, depth, frame.intrinsics, frame.q)
        return result, self.scan_rows(result, depth, frame.intrinsics, rows)
