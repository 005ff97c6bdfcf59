"""Motion blur predicted for a frame taken while the camera moves: how far, at most, any point of the scene
at or beyond the nearest depth travels across the image during the exposure. Pure: numbers in, pixels out.

A point at depth z seen at image offset (x, y) from the principal point (r = its distance, f the focal
length) moves across the image at, for the camera's velocity (v, w) in its optical frame:
- lateral translation: f * |v_xy| / z;
- translation along the axis: r * |v_z| / z (the image grows or shrinks about the centre);
- tilt about x or y: (f + r^2 / f) * |w_xy|;
- roll about the axis: r * |w_z|.
Their sum at the nearest depth and the image's farthest corner bounds every pixel's speed; times the
exposure it is the blur in pixels.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.arm import CameraFrame, CameraIntrinsics
from schemas.perception import ArmMatch
from services.perception.pipeline import frame_arrays
from sonrt.camera import CameraPose

NEAREST_PERCENTILE = 5  # of the valid depth: the nearest surface, not one noisy pixel
# Every 4th pixel each way: a surface that matters for blur spans far more, and every frame pays for this
# (the whole image's percentile took 3.9 ms, this 0.14).
NEAREST_STRIDE = 4


def nearest_depth(depth: np.ndarray | None, fallback_m: float) -> float:
    """The depth of the nearest surface the frame shows [m]; `fallback_m` (the camera's least range) where it
    has no valid depth."""
    sampled = depth[::NEAREST_STRIDE, ::NEAREST_STRIDE] if depth is not None else np.empty(0)
    valid = sampled[sampled > 0]
    return float(np.percentile(valid, NEAREST_PERCENTILE)) if valid.size else fallback_m


def predicted_blur_px(
    linear: np.ndarray, angular: np.ndarray, depth_m: float, intrinsics: CameraIntrinsics, exposure_s: float
) -> float:
    """The blur bound [px] for a camera moving at `linear` [m/s] and `angular` [rad/s] (its optical frame)
    over a scene no nearer than `depth_m`, exposed for `exposure_s`."""
    if depth_m <= 0 or exposure_s < 0:
        raise ValueError(f"depth must be positive and exposure not negative, got {depth_m} m and {exposure_s} s")
    k = intrinsics
    f = max(k.fx, k.fy)
    radius = max(math.hypot(x, y) for x in (k.cx, k.width - k.cx) for y in (k.cy, k.height - k.cy))
    vx, vy, vz = (float(c) for c in linear)
    wx, wy, wz = (float(c) for c in angular)
    speed = (
        f * math.hypot(vx, vy) / depth_m
        + radius * abs(vz) / depth_m
        + (f + radius**2 / f) * math.hypot(wx, wy)
        + radius * abs(wz)
    )
    return speed * exposure_s


def frame_blur_px(
    frame: CameraFrame, matched: ArmMatch | None, camera_pose: CameraPose, depth_min_m: float
) -> float | None:
    """The predicted blur of `frame` [px], the camera's velocity from the arm's state matched to it; None where
    the arm's velocity there is not known (a frame without a stamp, an arm that sends none)."""
    if matched is None or matched.dq is None:
        return None
    velocity = camera_pose.camera_velocity(matched.q, matched.dq)
    _, depth = frame_arrays(frame)
    return predicted_blur_px(
        velocity.linear, velocity.angular, nearest_depth(depth, depth_min_m), frame.intrinsics, frame.exposure_s
    )
