"""Where the wrist camera is: forward kinematics of its mount frame times the hand-eye extrinsic.

camera (optical frame x right, y down, z forward)
  -> mount (the hand-eye extrinsic in `camera.mount_frame`: cell.yaml's, or the calibration's in force)
  -> base (forward kinematics of the joint state a frame was captured at).
Perception, the recorder and calibration all place the camera this one way.
"""

from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin

from schemas.config import CameraConfig
from sonrt.robot_model import ArmModel, load_arm_model
from sonrt.transforms import from_pose


def mount_transform(camera: CameraConfig) -> pin.SE3:
    """The optical frame in the mount frame (the camera config's mount)."""
    return from_pose(camera.mount)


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

    def camera_velocity(self, q: list[float] | np.ndarray, dq: list[float] | np.ndarray) -> pin.Motion:
        """The camera's velocity at joint state (q, dq), in its own optical frame (linear [m/s], angular [rad/s])."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        if q.shape != (self.arm.model.nq,) or dq.shape != (self.arm.model.nv,):
            raise ValueError(f"expected {self.arm.model.nq} joint values and velocities, got {q.shape} and {dq.shape}")
        with self._lock:
            pin.forwardKinematics(self.arm.model, self._data, q, dq)
            mount = pin.getFrameVelocity(self.arm.model, self._data, self._mount_frame_id, pin.LOCAL)
        return self.hand_eye.actInv(mount)
