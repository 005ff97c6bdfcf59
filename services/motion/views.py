"""Where the arm looks at a shelf row from, when the cell config does not list it: derived from the shelf.

The camera stands back VIEW_DISTANCE_M from the middle of the row's front, its image upright, looking
down at the row by at least MIN_TILT_DEG and more for low rows, so that it stays at about CAMERA_HEIGHT_M
(the two listed views of the default cell put it at 0.92-1.0 m, 10 and 35 degrees down). The hand pose
that puts the camera there (with cell.yaml's mount) is solved by IK from home, inside the joint limits by
a margin and clear of the fixtures.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from schemas.config import CellConfig
from services.motion.calibration_views import LIMIT_MARGIN_RAD, look_at
from services.motion.collision import CollisionScene
from services.motion.ik import ik_solutions, posture_cost
from sonrt.camera import mount_transform
from sonrt.robot_model import ArmModel

VIEW_DISTANCE_M = 0.55
CAMERA_HEIGHT_M = 0.92
MIN_TILT_DEG = 10.0


class ViewPoseError(ValueError):
    pass


def view_camera(cell: CellConfig, row: int) -> pin.SE3:
    """The camera pose that looks at the middle of `row`'s front."""
    shelf = cell.shelf
    middle = row * shelf.slots_per_row + shelf.slots_per_row // 2
    _, y, _ = shelf.slot_floor(middle)
    target = np.array(
        [
            shelf.front_x,
            shelf.center_y if shelf.slots_per_row % 2 == 0 else y,
            shelf.row_board_z[row] + cell.book_size()[2] / 2,
        ]
    )
    rise = min(
        max(CAMERA_HEIGHT_M - target[2], VIEW_DISTANCE_M * math.sin(math.radians(MIN_TILT_DEG))), 0.95 * VIEW_DISTANCE_M
    )
    tilt = math.asin(rise / VIEW_DISTANCE_M)
    eye = target + np.array([-VIEW_DISTANCE_M * math.cos(tilt), 0.0, rise])
    return look_at(eye, target, np.array([0.0, -1.0, 0.0]))  # image right is the robot's right (-y): upright


def derive_view_poses(cell: CellConfig, arm: ArmModel, scene: CollisionScene) -> list[np.ndarray]:
    """One view configuration per row, top row first."""
    home = np.array(cell.poses.home)
    frame_id = arm.model.getFrameId(cell.camera.mount_frame)
    mount = mount_transform(cell.camera)
    poses = []
    for row in range(cell.shelf.rows):
        target = view_camera(cell, row) * mount.inverse()
        solutions = [
            q
            for q in ik_solutions(arm, target, home, frame_id=frame_id, rng=np.random.default_rng(row))
            if arm.limits.within(q, -LIMIT_MARGIN_RAD) and not scene.in_collision(q)
        ]
        if not solutions:
            raise ViewPoseError(
                f"no collision-free arm configuration looks at row {row}: list poses.views in the cell config"
            )
        poses.append(min(solutions, key=lambda q: posture_cost(q, home, arm.limits)))
    return poses
