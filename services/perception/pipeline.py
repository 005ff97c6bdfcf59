"""One frame in, detections and a row scan out: segmentation + geometry + slot assignment.

Pure: a function of (image, depth, intrinsics, joint state, config). The service wires it to Zenoh.

Where a book is. The view poses look down into the shelf at an angle and from the middle, so a
book's blob holds its front face (the spine, facing -x, out of the shelf), one side and, seen from
above, its top. Back-projecting the blob's pixel centroid at its median depth (the paper's method,
`centroid_point`) lands somewhere on that mix of faces: even moved half a book depth inwards it is
centimeters off (bench/perception.py: median 14 mm, p95 39 mm). Instead every blob pixel is
back-projected into the base frame and the book center is read off the point cloud of an upright box:
  x: the front face is the nearest plane (a low quantile of x over the blob's interior, away from
     edges where depth may belong to the board in front), plus half the book depth;
  y: the middle of the cloud's extent along the row (front, top and side faces span it alike);
  z: the top of the cloud (the top face, or the top edge of the spine) minus half the book height;
     when the image border cuts the book's top off (a view of the row below sees only the feet of the
     books above), the bottom of the cloud plus half the height instead.
Points past the book's back (seen around its edges) are dropped first.

A book knocked over lies on its side: its cloud is about a book's height long along the row and only
its thickness high. Split into books as wide as it is, it would be six phantoms low in the shelf (and
those nearest the row below silently dropped): it is one book, `lying`, centered in its cloud.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from schemas.arm import CameraFrame, CameraIntrinsics
from schemas.config import CameraConfig, CellConfig
from schemas.perception import ColorDictionary, Detection
from services.perception.geometry import back_project, project, robust_depth
from services.perception.segmentation import Blob, Segmentation, segment
from services.perception.slots import DEFAULT_TOLERANCE, RowScan, assign_slots, occupied_without_color
from sonrt.camera import CameraPose
from sonrt.robot_model import ArmModel
from sonrt.transforms import transform_points

SHELF_INWARD = np.array([1.0, 0.0, 0.0])  # the shelf opens towards -x: into the shelf is +x
MIN_POINTS = 20  # valid depth pixels a blob needs to be localized
FRONT_QUANTILE = 0.05  # of x over the interior: the front face, robust to depth noise
EXTENT_QUANTILE = 0.002  # trimmed from each end of the y and z extents: single stray pixels


def blob_points(
    blob: Blob, depth: np.ndarray, k: CameraIntrinsics, base_from_camera: pin.SE3, depth_min: float, depth_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """The blob's pixels with valid depth, back-projected into the base frame (N, 3), and which of
    them are in the blob's interior (N,)."""
    x, y, w, h = blob.bbox
    z = depth[y : y + h, x : x + w]
    valid = blob.mask & (z >= depth_min) & (z <= depth_max)  # 0 marks a hole
    vs, us = np.nonzero(valid)
    points = transform_points(base_from_camera, back_project(us + x, vs + y, z[vs, us], k))
    return points, blob.interior[vs, us]


def book_centers(
    interior: np.ndarray, points: np.ndarray, size: tuple[float, float, float], top_cut_off: bool = False
) -> list[np.ndarray]:
    """Centers of the upright books (thickness, depth, height = `size`, front facing -x) that one blob
    shows, from the base-frame points of its interior and of the whole blob. Books of one class that
    touch side by side make one blob as wide as all of them along the row: it is split evenly."""
    thickness, book_depth, height = size
    x_front = float(np.quantile(interior[:, 0], FRONT_QUANTILE))
    on_book = points[(points[:, 0] >= x_front - 0.005) & (points[:, 0] <= x_front + book_depth + 0.005)]
    if len(on_book) < MIN_POINTS:
        on_book = interior
    y_low, y_high = np.quantile(on_book[:, 1], [EXTENT_QUANTILE, 1 - EXTENT_QUANTILE])
    if top_cut_off:
        z = float(np.quantile(on_book[:, 2], EXTENT_QUANTILE)) + height / 2
    else:
        z = float(np.quantile(on_book[:, 2], 1 - EXTENT_QUANTILE)) - height / 2
    count = max(1, round((y_high - y_low) / thickness))
    ys = y_low + (np.arange(count) + 0.5) * (y_high - y_low) / count
    return [np.array([x_front, y, z]) + SHELF_INWARD * book_depth / 2 for y in ys]


def lying_center(points: np.ndarray, interior: np.ndarray, size: tuple[float, float, float]) -> np.ndarray | None:
    """The center of a book lying on its side that the blob shows, or None if the cloud is not one: along
    the row at least 3/4 of the book's height, and in height less than half of it (upright books of one class
    side by side are as long, but full height)."""
    thickness, book_depth, height = size
    x_front = float(np.quantile(interior[:, 0], FRONT_QUANTILE))
    on_book = points[(points[:, 0] >= x_front - 0.005) & (points[:, 0] <= x_front + book_depth + 0.005)]
    if len(on_book) < MIN_POINTS:
        return None
    (y_low, z_low), (y_high, z_high) = np.quantile(on_book[:, 1:], [EXTENT_QUANTILE, 1 - EXTENT_QUANTILE], axis=0)
    if y_high - y_low < 0.75 * height or z_high - z_low > 0.5 * height:
        return None
    return np.array([x_front + book_depth / 2, (y_low + y_high) / 2, z_high - thickness / 2])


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
    on whatever faces the blob shows; kept to measure against `book_centers`)."""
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
        self,
        cell: CellConfig,
        colors: ColorDictionary,
        arm: ArmModel | None = None,
        tolerance: float = DEFAULT_TOLERANCE,
    ):
        self.cell = cell
        self.colors = colors
        self.tolerance = tolerance
        self.camera_pose = CameraPose(cell.camera, arm)

    def set_camera(self, camera: CameraConfig) -> None:
        """Use another camera mount (a new calibration) from the next frame on."""
        self.camera_pose = CameraPose(camera, self.camera_pose.arm)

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
        detections = [d for blob in seg.blobs for d in self._locate(blob, depth, intrinsics, base_from_camera)]
        return FrameResult(detections=detections, segmentation=seg, base_from_camera=base_from_camera)

    def _locate(
        self, blob: Blob, depth: np.ndarray, intrinsics: CameraIntrinsics, base_from_camera: pin.SE3
    ) -> list[Detection]:
        camera = self.cell.camera
        size = self.cell.book_size(blob.cls)
        points, in_interior = blob_points(blob, depth, intrinsics, base_from_camera, camera.depth_min, camera.depth_max)
        interior = points[in_interior]
        if len(interior) < MIN_POINTS:
            return []  # (almost) no depth on this blob: it cannot be localized
        cut = top_cut_off(blob, depth.shape[0], base_from_camera)
        confidence = float(np.clip(blob.rectangularity * len(interior) / int(blob.interior.sum()), 0.0, 1.0))
        lying = None if cut else lying_center(points, interior, size)
        if lying is not None:
            return [
                Detection(
                    cls=blob.cls,
                    position_base=tuple(float(c) for c in lying),
                    pixel=blob.centroid,
                    area=blob.area,
                    confidence=confidence,
                    pose="lying",
                )
            ]
        centers = book_centers(interior, points, size, cut)
        if len(centers) == 1:
            pixels = [blob.centroid]
        else:  # each book of a split blob: where its front face's middle is in the image
            fronts = np.array(centers) - SHELF_INWARD * size[1] / 2
            projected = project(transform_points(base_from_camera.inverse(), fronts), intrinsics)
            pixels = [(float(u), float(v)) for u, v in projected]
        return [
            Detection(
                cls=blob.cls,
                position_base=tuple(float(c) for c in center),
                pixel=pixel,
                area=blob.area // len(centers),
                confidence=confidence,
            )
            for center, pixel in zip(centers, pixels)
        ]

    def scan_rows(
        self, result: FrameResult, depth: np.ndarray, intrinsics: CameraIntrinsics, rows: list[int]
    ) -> RowScan:
        for row in rows:
            if not 0 <= row < self.cell.shelf.rows:
                raise ValueError(f"row {row} outside 0..{self.cell.shelf.rows - 1}")
        by_color = assign_slots(result.detections, self.cell, rows, tolerance=self.tolerance)
        flagged = {a.slot for a in by_color.anomalies}
        # Depth is searched for objects of no known color only where color found nothing.
        empty = [k for k, token in by_color.tokens.items() if token is None and k not in flagged]
        if not empty:
            return by_color
        unknown = occupied_without_color(
            depth,
            intrinsics,
            result.base_from_camera,
            result.segmentation.union_mask(),
            self.cell,
            empty,
            min_area=self.colors.min_blob_area,
        )
        if not unknown:
            return by_color
        return assign_slots(result.detections, self.cell, rows, unknown, self.tolerance)

    def process(
        self, frame: CameraFrame, rows: list[int], q: Sequence[float] | None = None
    ) -> tuple[FrameResult, RowScan]:
        """Detections in a camera frame seen from the joint state `q` (default: the frame's own), and the
        scan of `rows` they give."""
        rgb, depth = frame_arrays(frame)
        if depth is None:
            raise ValueError("the frame has no depth image: books cannot be localized")
        result = self.detect_at(rgb, depth, frame.intrinsics, frame.q if q is None else q)
        return result, self.scan_rows(result, depth, frame.intrinsics, rows)
