"""The RealSense driver on the bus: the camera role (docs/camera-contract.md) for a D415 or D435, or a
librealsense recording played back in its place (SONRT_REALSENSE_PLAYBACK).

`capture` takes the first frameset after the request, depth aligned to colour and in metres; `frames`
streams every capture; `info` gives the device's own intrinsics and depth scale. A device that is gone
is answered with `unavailable` within a second, and opened again once it is back
(services/realsense/device.py).

The joint state a frame carries: a camera cannot know it. For now the driver takes the latest `arm/state`
it has heard when the frame arrives, and refuses a capture (`unavailable`) until one has come; matching
frames to the arm by time (issue 28, section 1) replaces this.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable

from schemas import endpoints
from schemas.arm import ArmState, CameraInfo, CameraInfoQuery, CaptureRequest
from schemas.settings import RealsenseSettings
from services.realsense.device import Camera, Source, Unavailable
from services.realsense.frames import FrameError, camera_frame
from sonrt.bus import Encoded, ServiceError

FIRST_OPEN_S = 10.0  # how long setup waits for the first attempt to open the device (found or not)


FIRST_ARM_STATE_S = 1.0  # a capture's wait for the first arm state (the subscription's first sample after start)


class LatestArmState:
    """The arm's latest state, as heard on arm/state (a stand-in for matching by time)."""

    def __init__(self) -> None:
        self._arrived = threading.Condition()
        self._state: ArmState | None = None

    def update(self, state: ArmState) -> None:
        with self._arrived:
            self._state = state
            self._arrived.notify_all()

    def latest(self, wait_s: float = FIRST_ARM_STATE_S) -> ArmState:
        """The latest state; before the first, wait up to `wait_s` for it (a capture just after the driver
        started comes before its subscription's first sample), then refuse."""
        with self._arrived:
            if not self._arrived.wait_for(lambda: self._state is not None, wait_s):
                raise ServiceError("unavailable", "no arm state on arm/state yet: a frame carries the arm's joints")
            assert self._state is not None
            return self._state


def source_of(settings: RealsenseSettings) -> Source:
    return Source(
        serial=settings.serial,
        playback=settings.playback,
        width=settings.width,
        height=settings.height,
        fps=settings.fps,
        filters=tuple(settings.filters),
    )


def setup(node) -> Callable[[], None]:
    settings = RealsenseSettings()
    camera = Camera(source_of(settings), node.log)
    camera.start()
    if not camera.wait_tried(FIRST_OPEN_S):
        node.log.warning("the camera did not open within %g s; serving, and still trying", FIRST_OPEN_S)
    arm = LatestArmState()
    node.subscribe(endpoints.arm_state, arm.update)
    frames = node.publisher(endpoints.camera_frames)
    frame_ids = itertools.count(1)

    def capture(request: CaptureRequest):
        arm.latest()  # refused before the first arm state, without waiting for a frame
        try:
            images = camera.capture(request.depth)
            state = arm.latest()  # the state as the frame arrived (not yet matched by time)
            d = images.description
            frame = camera_frame(
                images.color,
                images.depth,
                d.depth_scale,
                d.intrinsics,
                state.q,
                state.sim_time,
                next(frame_ids),
                images.stamp,
                frame_period_s=1.0 / settings.fps,
                exposure_s=images.exposure_s or settings.exposure_s,
            )
        except (Unavailable, FrameError) as exc:
            raise ServiceError("unavailable", str(exc)) from exc
        once = Encoded.of(frame)  # for both
        frames.put(once)  # streamed, for the recorder; the reply goes to the asker
        return once

    def info(_query: CameraInfoQuery) -> CameraInfo:
        try:
            d = camera.description()
        except Unavailable as exc:
            raise ServiceError("unavailable", str(exc)) from exc
        return CameraInfo(intrinsics=d.intrinsics, depth_scale=d.depth_scale, device=d.device, serial=d.serial)

    node.serve(endpoints.camera_capture, capture)
    node.serve(endpoints.camera_info, info)
    return camera.close
