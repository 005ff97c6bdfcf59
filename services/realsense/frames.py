"""From a RealSense's images to the camera contract's (docs/camera-contract.md), without librealsense:
depth from raw z16 units to float32 metres (0 where the device has no depth), colour as RGB bytes, the
colour stream's intrinsics as `CameraIntrinsics`, and the `CameraFrame` they make. Pure: numpy arrays
and plain numbers in, messages out; services/realsense/device.py gets the arrays from the device."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from schemas.arm import CameraFrame, CameraIntrinsics


class FrameError(ValueError):
    """Images that do not make a frame: a wrong shape, type or size, or a depth scale that is no scale."""


class Intrinsics(Protocol):
    """What librealsense's `rs.intrinsics` has (and a test's stand-in)."""

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float


def intrinsics_of(device: Intrinsics) -> CameraIntrinsics:
    """The contract's pinhole model from the device's (librealsense names the principal point ppx, ppy)."""
    values = (device.fx, device.fy, device.ppx, device.ppy)
    if device.width <= 0 or device.height <= 0 or not all(np.isfinite(v) for v in values):
        raise FrameError(f"intrinsics that are no camera's: {device.width}x{device.height}, fx fy cx cy {values}")
    if device.fx <= 0 or device.fy <= 0:
        raise FrameError(f"a focal length that is not positive: fx {device.fx}, fy {device.fy}")
    return CameraIntrinsics(
        width=int(device.width),
        height=int(device.height),
        fx=float(device.fx),
        fy=float(device.fy),
        cx=float(device.ppx),
        cy=float(device.ppy),
    )


def depth_metres(raw: np.ndarray, depth_scale: float) -> np.ndarray:
    """z16 units times the device's scale, as float32 metres; 0 where the device has none (raw 0)."""
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise FrameError(f"depth must be height x width uint16 (z16), got {raw.shape} {raw.dtype}")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise FrameError(f"the depth scale must be a positive number of metres per unit, got {depth_scale}")
    return (raw.astype(np.float32) * np.float32(depth_scale)).astype("<f4")  # raw 0 stays 0


def rgb_bytes(color: np.ndarray) -> bytes:
    """The colour image as height x width x 3 RGB bytes, row-major (the stream is asked for as rgb8)."""
    if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
        raise FrameError(f"colour must be height x width x 3 uint8 (rgb8), got {color.shape} {color.dtype}")
    return np.ascontiguousarray(color).tobytes()


def camera_frame(
    color: np.ndarray,
    depth: np.ndarray | None,
    depth_scale: float,
    intrinsics: CameraIntrinsics,
    q: list[float],
    sim_time: float,
    frame_id: int,
    stamp: float,
    frame_period_s: float,
    exposure_s: float,
) -> CameraFrame:
    """One capture: colour and (when asked) depth aligned to it, at the colour stream's intrinsics, exposed
    at `stamp` (host clock). `q` and `sim_time` are the arm's latest (the caller's: the camera cannot know
    them; perception matches the arm's states to `stamp`)."""
    size = (intrinsics.height, intrinsics.width)
    if color.shape[:2] != size:
        raise FrameError(f"colour is {color.shape[1]}x{color.shape[0]}, the intrinsics say {size[1]}x{size[0]}")
    if depth is not None and depth.shape != size:
        raise FrameError(f"depth is {depth.shape[::-1]} and not aligned to colour ({size[1]}x{size[0]})")
    return CameraFrame(
        intrinsics=intrinsics,
        rgb=rgb_bytes(color),
        depth=None if depth is None else depth_metres(depth, depth_scale).tobytes(),
        q=q,
        sim_time=sim_time,
        stamp=stamp,
        frame_id=frame_id,
        frame_period_s=frame_period_s,
        exposure_s=exposure_s,
    )
