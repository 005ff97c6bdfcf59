"""Where the arm looks at the calibration board from: a view set for hand-eye calibration.

Hand-eye solvers need the camera's rotation to vary about more than one axis between views (with
rotations about one axis only, the translation along it is unobservable). The views here tilt the
line of sight to the board's center about the board's x and y axes (`TILTS_DEG`, a 3 x 3 grid) and
turn the camera about that line (`ROLLS_DEG`), at two distances, so the set spans 40 degrees about
two axes and 50 about the third. Each candidate must: have an IK solution of the hand pose it needs,
keep the whole board inside the image with a margin (room for a mount that is off by centimetres),
and be collision-free with the shelf, the board's plate and the floor. The chosen views are ordered
so the arm goes from each to its nearest neighbour.

Pure: the cell config and the current camera mount in, joint configurations out.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from schemas.arm import CameraIntrinsics
from schemas.config import CellConfig
from services.motion.collision import CollisionScene
from services.motion.ik import ik_solutions, posture_cost
from sonrt import charuco
from sonrt.robot_model import ArmModel

TILTS_DEG = (-20.0, 0.0, 20.0)  # of the line of sight from the board's normal, about its x and its y
ROLLS_DEG = (-25.0, 25.0, 0.0)  # of the camera about its line of sight
DISTANCES_M = (0.40, 0.46)  # from the camera to the board's center
IMAGE_MARGIN_PX = (
    45  # the board's outer corners stay this far inside the image (a mount off by 2 cm and 3 degrees moves it ~60 px)
)
MIN_SPAN_DEG = 30.0  # about each of at least two axes
# Views keep this far from the joint limits: a servo settling at a view may overshoot it by a little,
# and the next motion must start inside the limits.
LIMIT_MARGIN_RAD = 0.05
IK_ATTEMPTS = 12


class ViewPlanningError(ValueError):
    pass


@dataclass(frozen=True)
class CalibrationView:
    label: str
    q: np.ndarray
    base_from_camera: pin.SE3  # where the camera is at q, with the mount motion knows now


def look_at(eye: np.ndarray, target: np.ndarray, image_right: np.ndarray) -> pin.SE3:
    """A camera optical frame (z forward, x right, y down) at `eye` looking at `target`, its x as close
    to `image_right` as the line of sight allows."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = image_right - (image_right @ z) * z
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), eye)


def camera_candidates(cell: CellConfig) -> list[tuple[str, pin.SE3]]:
    """Every camera pose of the grid (tilts x rolls x distances), in rounds: each round has every tilt
    once, extreme tilts first, each with another roll and distance than in the rounds before."""
    board = cell.calibration_board
    center = charuco.board_center(board)
    toward_viewer = -center.rotation[:, 2]  # board z points into the board
    board_x, board_y = center.rotation[:, 0], center.rotation[:, 1]
    tilts = sorted(itertools.product(TILTS_DEG, TILTS_DEG), key=lambda t: -(abs(t[0]) + abs(t[1])))
    candidates = []
    for round_ in range(len(ROLLS_DEG) * len(DISTANCES_M)):
        for i, (tilt_x, tilt_y) in enumerate(tilts):
            roll = ROLLS_DEG[(i + round_) % len(ROLLS_DEG)]
            distance = DISTANCES_M[round_ % len(DISTANCES_M)]
            sight = pin.exp3(board_x * np.radians(tilt_x)) @ pin.exp3(board_y * np.radians(tilt_y)) @ toward_viewer
            camera = look_at(center.translation + distance * sight, center.translation, board_x)
            camera = camera * pin.SE3(pin.exp3(np.array([0.0, 0.0, np.radians(roll)])), np.zeros(3))
            candidates.append((f"tilt {tilt_x:+.0f}/{tilt_y:+.0f} deg, roll {roll:+.0f} deg, {distance:.2f} m", camera))
    return candidates


def board_in_image(
    cell: CellConfig, base_from_camera: pin.SE3, k: CameraIntrinsics, margin_px: float = IMAGE_MARGIN_PX
) -> bool:
    """The chessboard's four outer corners project inside an image of intrinsics `k`, `margin_px` from its edges."""
    board = cell.calibration_board
    width, height = board.size
    corners = [charuco.board_origin(board).act(np.array([x, y, 0.0])) for x in (0.0, width) for y in (0.0, height)]
    for corner in corners:
        p = base_from_camera.actInv(corner)
        if p[2] <= 0.05:
            return False
        u, v = k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy
        if not (margin_px <= u <= k.width - margin_px and margin_px <= v <= k.height - margin_px):
            return False
    return True


def rotation_spans_deg(cameras: list[pin.SE3]) -> tuple[float, float, float]:
    """The range of the cameras' orientations about each axis of their mean orientation [deg]."""
    u, _, vt = np.linalg.svd(sum(c.rotation for c in cameras))
    mean = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    vectors = np.degrees([pin.log3(mean.T @ c.rotation) for c in cameras])
    return tuple(float(v) for v in vectors.max(axis=0) - vectors.min(axis=0))


def plan_calibration_views(
    cell: CellConfig,
    arm: ArmModel,
    scene: CollisionScene,
    mount_from_camera: pin.SE3,
    mount_frame: str,
    count: int,
    q_seed: np.ndarray,
    rng: np.random.Generator,
    intrinsics: CameraIntrinsics,
) -> list[CalibrationView]:
    """`count` collision-free views of the board in images of `intrinsics` (the camera's own), their IK
    seeded from `q_seed` and ordered for travel from it."""
    if cell.calibration_board is None:
        raise ViewPlanningError("the cell config has no calibration_board")
    frame_id = arm.model.getFrameId(mount_frame)
    feasible: list[CalibrationView] = []
    seed = np.asarray(q_seed, float)
    rejected: dict[str, int] = {"unreachable": 0, "board not in the image": 0, "in collision": 0}
    for label, camera in camera_candidates(cell):
        if not board_in_image(cell, camera, intrinsics):
            rejected["board not in the image"] += 1
            continue
        target = camera * mount_from_camera.inverse()
        solutions = ik_solutions(arm, target, seed, frame_id=frame_id, rng=rng, attempts=IK_ATTEMPTS)
        inside = [q for q in solutions if arm.limits.within(q, -LIMIT_MARGIN_RAD)]
        free = [q for q in inside if not scene.in_collision(q)]
        if not free:
            rejected["unreachable" if not inside else "in collision"] += 1
            continue
        q = min(free, key=lambda q: posture_cost(q, seed, arm.limits))
        feasible.append(CalibrationView(label, q, camera))
        if len(feasible) == count:
            break
    if len(feasible) < count:
        reasons = ", ".join(f"{n} {why}" for why, n in rejected.items() if n)
        raise ViewPlanningError(f"only {len(feasible)} of {count} calibration views are feasible ({reasons})")
    spans = sorted(rotation_spans_deg([v.base_from_camera for v in feasible]), reverse=True)
    if spans[1] < MIN_SPAN_DEG:
        raise ViewPlanningError(
            f"the views span {spans[0]:.0f} and {spans[1]:.0f} degrees; {MIN_SPAN_DEG:.0f} about two axes are needed"
        )
    return nearest_neighbour_order(feasible, np.asarray(q_seed, float))


def nearest_neighbour_order(views: list[CalibrationView], start: np.ndarray) -> list[CalibrationView]:
    left, ordered, at = list(views), [], start
    while left:
        nearest = min(left, key=lambda v: float(np.max(np.abs(v.q - at))))  # the slowest joint sets the time
        left.remove(nearest)
        ordered.append(nearest)
        at = nearest.q
    return ordered
