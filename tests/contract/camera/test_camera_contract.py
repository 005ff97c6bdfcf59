"""Conformance of an RGB-D camera driver to docs/camera-contract.md: captures with and without depth,
the stream of every capture, the device's own description, and a bad request. Nothing here moves the
arm: the suite is meant to be run against a real camera driver (`--camera-cell`, `--camera-connect`:
tests/contract/conftest.py) as well as against sim_arm. A frame carries the joint state it was taken
at, so the camera's cell must have an arm publishing its state (a real one, or sim_arm's)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import zenoh

from schemas import endpoints
from schemas.arm import ArmState, CameraFrame, CameraInfo, CameraInfoQuery, CaptureRequest
from schemas.common import ErrorReply
from schemas.config import CameraConfig
from schemas.interface import Query
from sonrt.bus import JSON, ServiceNode, decode
from sonrt.config import load_cell_config

pytestmark = pytest.mark.e2e

WAIT_S = 30.0
STILL_RAD = 0.005  # how far the arm may have moved between a state and the capture after it


class Camera:
    """The camera's endpoints on one node, the frames it streams, and the arm state of its cell."""

    def __init__(self, node: ServiceNode):
        self.node = node
        self.frames: list[CameraFrame] = []
        self.state: ArmState | None = None  # the arm's latest
        self.states_received = 0
        self.changed = threading.Condition()
        node.subscribe(endpoints.camera_frames, self._on_frame)
        node.subscribe(endpoints.arm_state, self._on_state)

    def _on_frame(self, frame: CameraFrame) -> None:
        with self.changed:
            self.frames.append(frame)
            del self.frames[:-20]  # 2 MB each
            self.changed.notify_all()

    def _on_state(self, state: ArmState) -> None:
        with self.changed:
            self.state = state
            self.states_received += 1
            self.changed.notify_all()

    def wait(self, condition, what: str, timeout_s: float = WAIT_S) -> None:
        with self.changed:
            assert self.changed.wait_for(condition, timeout_s), what

    def capture(self, depth: bool) -> CameraFrame:
        return self.node.ask(endpoints.camera_capture, CaptureRequest(depth=depth))  # the table's 5 s

    def info(self) -> CameraInfo:
        return self.node.ask(endpoints.camera_info, CameraInfoQuery())

    def streamed(self, frame: CameraFrame) -> CameraFrame:
        """The frame of camera/frames with `frame`'s id (waited for)."""
        self.wait(lambda: any(f.frame_id == frame.frame_id for f in self.frames), "the frame on camera/frames")
        with self.changed:
            return next(f for f in self.frames if f.frame_id == frame.frame_id)

    def q(self) -> np.ndarray:
        """The arm's joint state, fresh (one published after this call)."""
        with self.changed:
            seen = self.states_received
            fresh = self.changed.wait_for(lambda: self.states_received > seen, WAIT_S)
            assert fresh and self.state is not None, f"no arm state in the camera's cell within {WAIT_S:g} s"
            return np.array(self.state.q)

    def raw_request(self, endpoint: Query, payload: bytes) -> list[zenoh.Reply]:
        """The replies to a request sent as bytes, past the models' checks (what a faulty client sends)."""
        return list(self.node.session.get(self.node.keys.of(endpoint), payload=payload, encoding=JSON, timeout=10))


@pytest.fixture(scope="module")
def camera(camera_node: ServiceNode) -> Camera:
    return Camera(camera_node)


@pytest.fixture(scope="module")
def configured() -> CameraConfig:
    """The cell's camera as its config gives it (SONRT_CELL_CONFIG, as the driver's), for the stream size."""
    return load_cell_config().camera


def depth_of(frame: CameraFrame) -> np.ndarray:
    assert frame.depth is not None
    k = frame.intrinsics
    return np.frombuffer(frame.depth, dtype="<f4").reshape(k.height, k.width)


def test_a_capture_with_depth_has_colour_and_depth_in_metres_at_the_stream_size(camera, configured):
    frame = camera.capture(depth=True)
    k = frame.intrinsics
    assert (k.width, k.height) == (configured.width, configured.height)
    assert len(frame.rgb) == 3 * k.width * k.height  # uint8 RGB
    assert frame.depth is not None and len(frame.depth) == 4 * k.width * k.height  # float32, aligned to colour
    assert k.fx > 0 and k.fy > 0 and 0 < k.cx < k.width and 0 < k.cy < k.height
    depth = depth_of(frame)
    assert np.all(np.isfinite(depth)) and np.all(depth >= 0), "invalid depth is 0, never NaN, inf or negative"
    valid = depth[depth > 0]
    assert valid.size > 0.1 * depth.size, f"only {valid.size} of {depth.size} pixels have a depth"
    # metres, the device's depth scale applied: raw z16 units (millimetres) would put the median in the hundreds
    assert 0.05 < float(np.median(valid)) < 10.0, float(np.median(valid))
    assert np.count_nonzero(np.frombuffer(frame.rgb, np.uint8)) > 0, "an all-black colour image"


def test_a_capture_without_depth_has_colour_only_at_the_same_intrinsics(camera):
    with_depth = camera.capture(depth=True)
    frame = camera.capture(depth=False)
    assert frame.depth is None
    assert frame.intrinsics == with_depth.intrinsics
    assert len(frame.rgb) == 3 * frame.intrinsics.width * frame.intrinsics.height


def test_every_capture_is_streamed_on_camera_frames(camera):
    captured = [camera.capture(depth=True), camera.capture(depth=False)]
    assert captured[1].frame_id > captured[0].frame_id, "each capture has a frame id of its own, counting up"
    for frame in captured:
        streamed = camera.streamed(frame)
        assert streamed.rgb == frame.rgb and streamed.depth == frame.depth
        assert streamed.intrinsics == frame.intrinsics and streamed.q == frame.q


def test_a_capture_carries_the_joint_state_it_was_taken_at(camera):
    q = camera.q()
    frame = camera.capture(depth=True)
    assert np.max(np.abs(np.array(frame.q) - q)) < STILL_RAD
    assert np.max(np.abs(camera.q() - np.array(frame.q))) < STILL_RAD


def test_a_capture_is_stamped_with_its_time_and_the_stamps_never_go_back(camera):
    """The host-clock time a frame was exposed, which perception matches the arm's states to (a simulator's
    clock is its cell's, and renders two captures asked for at once at one instant; a real camera's,
    librealsense's global time)."""
    first, second = camera.capture(depth=False), camera.capture(depth=False)
    assert first.stamp is not None and second.stamp is not None, "a frame says when it was taken"
    assert np.isfinite(first.stamp) and second.stamp >= first.stamp


def test_a_capture_says_its_streams_frame_period_and_its_exposure(camera):
    """What a capture costs the job in robot time (a frame period: it waits for a frame exposed after the
    request), and what perception predicts a frame's motion blur from (its exposure, within the period)."""
    frame = camera.capture(depth=False)
    assert 0 < frame.frame_period_s <= 1 / 5, "a stream of at least 5 frames a second"
    assert 0 < frame.exposure_s <= frame.frame_period_s, "a frame is exposed within its period"


def test_camera_info_gives_the_frames_intrinsics_and_a_depth_scale(camera):
    info = camera.info()
    assert info.intrinsics == camera.capture(depth=True).intrinsics
    assert info.depth_scale > 0
    assert info.device.strip(), "the device says what it is"


@pytest.mark.parametrize(
    "endpoint, payload",
    [
        (endpoints.camera_capture, b'{"depth": "perhaps"}'),
        (endpoints.camera_capture, b'{"depth": true, "exposure": 3}'),
        (endpoints.camera_capture, b"{not json"),
        (endpoints.camera_info, b'{"serial": "x"}'),
    ],
    ids=["capture-wrong-type", "capture-unknown-field", "capture-not-json", "info-unknown-field"],
)
def test_a_bad_request_gets_an_invalid_request_reply_and_the_camera_keeps_serving(camera, endpoint, payload):
    replies = camera.raw_request(endpoint, payload)
    assert len(replies) == 1 and replies[0].err is not None, replies
    error = decode(replies[0].err.payload.to_bytes(), str(replies[0].err.encoding), ErrorReply)
    assert error.kind == "invalid_request", error
    frame = camera.capture(depth=False)  # still serving, and still streaming
    assert camera.streamed(frame).frame_id == frame.frame_id
    assert camera.info().intrinsics == frame.intrinsics
