"""From pixels and depth to points in the robot base frame.

camera (pinhole, optical frame x right, y down, z forward)
  -> hand (the configured hand-eye extrinsic, in `camera.mount_frame`)
  -> base (forward kinematics of the joint state the frame was captured at).
"""

from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin

from schemas.arm import CameraIntrinsics
from schemas.config import CameraConfig
from sonrt.robot_model import ArmModel, load_arm_model
from sonrt.transforms import pose


def back_project(
    u: np.ndarray | float, v: np.ndarray | float, z: np.ndarray | float, k: CameraIntrinsics
) -> np.ndarray:
    """Pixel(s) (u, v) at depth z (along the optical axis) -> point(s) in the camera frame, shape (..., 3)."""
    u, v, z = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(z, float))
    return np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=-1)


def project(points_cam: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    """Camera-frame point(s) (..., 3) -> pixel(s) (..., 2)."""
    p = np.asarray(points_cam, float)
    return np.stack([k.fx * p[..., 0] / p[..., 2] + k.cx, k.fy * p[..., 1] / p[..., 2] + k.cy], axis=-1)


def robust_depth(values: np.ndarray, depth_min: float, depth_max: float) -> tuple[float | None, float]:
    """Median of the valid depths (0 = invalid; outside the sensor range = invalid) and the valid share."""
    values = np.asarray(values, np.float32).ravel()
    valid = values[(values >= depth_min) & (values <= depth_max)]
    if valid.size == 0:
        return None, 0.0
    return float(np.median(valid)), valid.size / values.size


def mount_transform(camera: CameraConfig) -> pin.SE3:
    """The optical frame in the mount frame, from the configured xyz and roll-pitch-yaw."""
    return pose(camera.mount_xyz, camera.mount_rpy)


class CameraPose:
    """Where the camera is for a joint state: FK of the mount frame times the hand-eye extrinsic."""

    def __init__(self, camera: CameraConfig, arm: ArmModel | None = None):
        self.arm = arm or load_arm_model()
        if not self.arm.model.existFrame(camera.mount_frame):
            raise ValueError(f"camera mount frame {camera.mount_frame!r} is not in the robot model")
        self._mount_frame_id = self.arm.model.getFrameId(camera.mount_frame)
        self._data = self.arm.model.createData()
        self._lock = threading.Lock()  # scans and board views ask from different threads
        self.hand_eye = mount_transform(camera)

    def base_from_mount(self, q: list[float] | np.ndarray) -> pin.SE3:
        q = np.asarray(q, float)
        if q.shape != (self.arm.model.nq,):
            raise ValueError(f"expected {self.arm.model.nq} joint values, got shape {q.shape}")
        with self._lock:
            pin.forwardKinematics(self.arm.model, self._data, q)
            return pin.updateFramePlacement(self.arm.model, self._data, self._mount_frame_id).copy()

    def base_from_camera(self, q: list[float] | np.ndarray) -> pin.SE3:
        return self.base_from_mount(q) * self.hand_eye
