"""From pixels and depth to points in the camera frame and back (the pinhole model).

Camera frame to base: `sonrt.camera.CameraPose` (the hand-eye mount and forward kinematics).
"""

from __future__ import annotations

import numpy as np

from schemas.arm import CameraIntrinsics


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
