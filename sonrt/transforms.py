"""Rigid transforms in one convention for the whole cell: poses as pinocchio SE3, orientations as
roll-pitch-yaw the way URDF and `cell.yaml` write them (R = Rz(yaw) Ry(pitch) Rx(roll))."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from schemas.common import Pose


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    return pin.rpy.rpyToMatrix(*map(float, rpy))


def matrix_rpy(rotation: np.ndarray) -> tuple[float, float, float]:
    roll, pitch, yaw = pin.rpy.matrixToRpy(np.asarray(rotation, float))
    return float(roll), float(pitch), float(yaw)


def pose(xyz: Sequence[float], rpy: Sequence[float]) -> pin.SE3:
    return pin.SE3(rpy_matrix(rpy), np.asarray(xyz, float))


def pose_xyz_rpy(transform: pin.SE3) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    x, y, z = transform.translation
    return (float(x), float(y), float(z)), matrix_rpy(transform.rotation)


def as_pose(transform: pin.SE3) -> Pose:
    xyz, rpy = pose_xyz_rpy(transform)
    return Pose(xyz=xyz, rpy=rpy)


def from_pose(message: Pose) -> pin.SE3:
    return pose(message.xyz, message.rpy)


def rotation_angle(a: np.ndarray, b: np.ndarray | None = None) -> float:
    """The angle [rad] of rotation `a`, or of the rotation from `a` to `b`."""
    relative = a if b is None else np.asarray(a, float).T @ np.asarray(b, float)
    return float(np.linalg.norm(pin.log3(relative)))


def transform_points(transform: pin.SE3, points: np.ndarray) -> np.ndarray:
    """Apply `transform` to points (..., 3)."""
    return np.asarray(points, float) @ transform.rotation.T + transform.translation
