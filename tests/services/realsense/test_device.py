"""Whether the driver aligns depth to colour: always for a device whose depth camera is not its colour
camera (every D4xx), never for depth already in the colour camera's geometry (a recording of the
simulator's camera), judged from librealsense's own stream profiles."""

from __future__ import annotations

import pyrealsense2 as rs
import pytest

from services.realsense.device import _same_geometry


def profiles(depth_ppx: float, offset_m: float) -> tuple[rs.software_device, list[rs.video_stream_profile]]:
    """A software device and its depth and colour profiles (which live as long as it does): the colour
    camera's intrinsics but for the depth's principal point, the depth camera `offset_m` beside it."""
    device = rs.software_device()
    found = []
    for name, stream, fmt, bpp, uid, ppx in (
        ("Stereo Module", rs.stream.depth, rs.format.z16, 2, 0, depth_ppx),
        ("RGB Camera", rs.stream.color, rs.format.rgb8, 3, 1, 320.0),
    ):
        k = rs.intrinsics()
        k.width, k.height, k.fx, k.fy, k.ppx, k.ppy = 640, 480, 605.0, 605.0, ppx, 240.0
        k.model, k.coeffs = rs.distortion.none, [0.0] * 5
        video = rs.video_stream()
        video.type, video.index, video.uid, video.width, video.height = stream, 0, uid, 640, 480
        video.fps, video.bpp, video.fmt, video.intrinsics = 30, bpp, fmt, k
        found.append(device.add_sensor(name).add_video_stream(video).as_video_stream_profile())
    extrinsics = rs.extrinsics()
    extrinsics.rotation, extrinsics.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [offset_m, 0.0, 0.0]
    found[0].register_extrinsics_to(found[1], extrinsics)
    return device, found


@pytest.mark.parametrize(
    "depth_ppx, offset_m, same",
    [(320.0, 0.0, True), (320.0, 0.015, False), (319.5, 0.0, False)],
    ids=["already-aligned", "a-baseline-apart", "other-intrinsics"],
)
def test_depth_is_aligned_unless_it_is_in_the_colour_cameras_geometry_already(depth_ppx, offset_m, same):
    device, (depth, color) = profiles(depth_ppx, offset_m)
    assert _same_geometry(depth, color) is same
    del depth, color, device  # the profiles before their device
