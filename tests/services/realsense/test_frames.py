"""The pure frame conversion: z16 units to float32 metres with 0 kept for no depth, RGB bytes, the
device's intrinsics, and images that make no frame refused."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pyrealsense2 as rs
import pytest

from services.realsense.frames import FrameError, camera_frame, depth_metres, intrinsics_of, rgb_bytes

Q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
SCALE = 0.0010000000474974513  # a D4xx's depth scale, as librealsense gives it (a float32)
TIMING = {"frame_period_s": 1 / 30, "exposure_s": 0.008}


def device_intrinsics(width=4, height=3, fx=605.0, fy=604.5, ppx=1.5, ppy=1.25):
    k = rs.intrinsics()
    k.width, k.height, k.fx, k.fy, k.ppx, k.ppy = width, height, fx, fy, ppx, ppy
    return k


def test_depth_is_the_raw_units_times_the_scale_in_float32_metres_and_0_where_there_is_none():
    raw = np.array([[0, 1, 655], [1000, 65535, 0]], dtype=np.uint16)
    depth = depth_metres(raw, SCALE)
    assert depth.dtype == np.dtype("<f4") and depth.shape == raw.shape
    assert depth[0, 0] == 0 and depth[1, 2] == 0
    np.testing.assert_allclose(depth, raw.astype(np.float64) * SCALE, rtol=1e-6)


@pytest.mark.parametrize("scale", [0.0, -0.001, float("nan"), float("inf")])
def test_a_depth_scale_that_is_no_scale_is_refused(scale):
    with pytest.raises(FrameError, match="depth scale"):
        depth_metres(np.zeros((2, 2), np.uint16), scale)


@pytest.mark.parametrize("raw", [np.zeros((2, 2), np.float32), np.zeros((2, 2, 1), np.uint16)])
def test_depth_that_is_not_z16_is_refused(raw):
    with pytest.raises(FrameError, match="z16"):
        depth_metres(raw, SCALE)


def test_colour_is_row_major_rgb_bytes_even_from_a_strided_view():
    color = np.arange(2 * 4 * 3, dtype=np.uint8).reshape(2, 4, 3)[:, ::2]  # not contiguous
    assert rgb_bytes(color) == bytes([0, 1, 2, 6, 7, 8, 12, 13, 14, 18, 19, 20])
    with pytest.raises(FrameError, match="rgb8"):
        rgb_bytes(np.zeros((2, 2, 4), np.uint8))


def test_the_intrinsics_are_the_devices_principal_point_included():
    k = intrinsics_of(device_intrinsics())
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (4, 3, 605.0, 604.5, 1.5, 1.25)


@pytest.mark.parametrize(
    "bad", [{"width": 0}, {"fx": 0.0}, {"fy": -1.0}, {"ppx": float("nan")}], ids=["no-width", "fx", "fy", "ppx"]
)
def test_intrinsics_that_are_no_cameras_are_refused(bad):
    values = {"width": 4, "height": 3, "fx": 605.0, "fy": 605.0, "ppx": 1.5, "ppy": 1.0} | bad
    with pytest.raises(FrameError):
        intrinsics_of(SimpleNamespace(**values))


def test_a_frame_has_the_colour_the_depth_in_metres_and_the_arms_state():
    k = intrinsics_of(device_intrinsics())
    color = np.full((3, 4, 3), 7, np.uint8)
    raw = np.full((3, 4), 500, np.uint16)
    frame = camera_frame(color, raw, SCALE, k, Q, sim_time=12.5, frame_id=3, stamp=1700000000.25, **TIMING)
    assert frame.rgb == color.tobytes() and frame.intrinsics == k
    assert frame.depth is not None
    assert np.frombuffer(frame.depth, "<f4") == pytest.approx(0.5, rel=1e-6)
    assert (frame.q, frame.sim_time, frame.frame_id) == (Q, 12.5, 3)
    assert (frame.frame_period_s, frame.exposure_s) == (TIMING["frame_period_s"], TIMING["exposure_s"])
    assert camera_frame(color, None, SCALE, k, Q, 12.5, 4, 0.0, **TIMING).depth is None


def test_images_not_at_the_intrinsics_size_make_no_frame():
    k = intrinsics_of(device_intrinsics())
    with pytest.raises(FrameError, match="colour"):
        camera_frame(np.zeros((4, 3, 3), np.uint8), None, SCALE, k, Q, 0.0, 1, 0.0, **TIMING)
    with pytest.raises(FrameError, match="aligned"):
        camera_frame(np.zeros((3, 4, 3), np.uint8), np.zeros((2, 4), np.uint16), SCALE, k, Q, 0.0, 1, 0.0, **TIMING)
