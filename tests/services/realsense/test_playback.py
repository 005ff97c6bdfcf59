"""The RealSense driver on a recording of the simulated camera (conftest.py): what the recording holds
(read with rosbags, not librealsense), what the driver says the device is, what it refuses, and a camera
unplugged (the recording moved away mid-capture) and plugged back."""

from __future__ import annotations

import re
import time
from collections import Counter

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from lab.realsense_recording import DEVICE, SERIAL
from schemas import endpoints
from schemas.arm import CameraFrame, CameraInfoQuery, CaptureRequest
from sonrt.bus import RequestFailed, ServiceNode
from sonrt.config import load_cell_config
from tests.services.realsense.conftest import FRAMES

UNPLUGGED_S = 10.0  # the bound on the driver noticing a recording moved away, and on its coming back
REPLY_S = 1.0  # an unplugged camera's error reply comes within this


def test_the_recording_holds_every_frame_at_the_simulators_timestamps(recording):
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    images: Counter[str] = Counter()
    stamps: dict[str, list[float]] = {"Depth": [], "Color": []}
    with Reader(recording.path) as reader:
        for connection, _, raw in reader.messages():
            stream = re.search(r"/(Depth|Color)_0/image/(data|metadata)", connection.topic)
            if stream is None:
                continue
            if stream[2] == "data":
                images[stream[1]] += 1
            else:
                text = typestore.deserialize_cdr(raw, connection.msgtype).data
                stamps[stream[1]].append(float(re.search(r"(?:^|;)timestamp=([0-9.]+)", text)[1]))
    assert images == {"Depth": FRAMES, "Color": FRAMES}
    expected = [t * 1000.0 for t in recording.sim_times]
    for stream, times in stamps.items():
        assert times == pytest.approx(expected, abs=1e-3), stream


@pytest.mark.e2e  # the driver's own process (conftest.py)
def test_info_is_the_devices_own(camera_node: ServiceNode):
    info = camera_node.ask(endpoints.camera_info, CameraInfoQuery())
    assert (info.device, info.serial) == (DEVICE, SERIAL)
    assert info.depth_scale == pytest.approx(0.001)
    c = load_cell_config().camera  # what the simulator rendered at
    assert (info.intrinsics.fx, info.intrinsics.fy, info.intrinsics.cx, info.intrinsics.cy) == (c.fx, c.fy, c.cx, c.cy)


def _capture(node: ServiceNode, timeout_s: float | None = None) -> CameraFrame | RequestFailed:
    try:
        return node.ask(endpoints.camera_capture, CaptureRequest(depth=True), timeout_s=timeout_s)
    except RequestFailed as failed:
        return failed


def _until(node: ServiceNode, done, what: str) -> CameraFrame | RequestFailed:
    deadline = time.monotonic() + UNPLUGGED_S
    while time.monotonic() < deadline:
        answer = _capture(node)
        assert isinstance(answer, CameraFrame) or answer.kind == "unavailable", answer  # never a hang
        if done(answer):
            return answer
    raise AssertionError(f"{what} within {UNPLUGGED_S:g} s")


@pytest.mark.e2e
def test_an_unplugged_camera_is_answered_unavailable_at_once_and_streams_again_once_back(
    playing_driver, camera_node: ServiceNode
):
    before = _capture(camera_node)
    assert isinstance(before, CameraFrame), before
    aside = playing_driver.playback.with_name("unplugged.db3")
    playing_driver.playback.rename(aside)
    try:
        # the driver finds the camera gone (the recording, once played to its end, is not there) ...
        _until(camera_node, lambda a: isinstance(a, RequestFailed) and "no recording" in str(a), "no camera gone")
        # ... and answers every capture after it with an error reply within a second
        replies = [_capture(camera_node, timeout_s=REPLY_S) for _ in range(3)]
        assert all(isinstance(r, RequestFailed) and r.kind == "unavailable" for r in replies), replies
    finally:
        aside.rename(playing_driver.playback)
    back = _until(camera_node, lambda a: isinstance(a, CameraFrame), "no frame once the camera was back")
    assert isinstance(back, CameraFrame) and isinstance(before, CameraFrame)
    assert back.frame_id > before.frame_id and back.depth is not None
    assert camera_node.ask(endpoints.camera_info, CameraInfoQuery()).serial == SERIAL
