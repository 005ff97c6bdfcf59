"""The RealSense device through librealsense (pyrealsense2): opened by serial number, or a recording
played back in its place; kept streaming on a thread of its own; a capture waits, at most
`CAPTURE_WAIT_S`, for a frameset that arrived after it asked; a device that gives no frames (unplugged,
stalled, a recording gone) is closed and opened again until it is back. A recording plays in a loop.

Depth and colour are streamed at the same size and rate (z16, rgb8); librealsense's filters run on every
frameset as it arrives (the temporal filter needs the stream, not only the captures); depth is aligned to
colour (rs.align) only for the framesets a capture takes. The numbers stay librealsense's here:
services/realsense/frames.py turns them into the contract's.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyrealsense2 as rs

from schemas.arm import CameraIntrinsics
from services.realsense.frames import intrinsics_of

CAPTURE_WAIT_S = 0.8  # a capture's wait for a fresh frameset: well under the 1 s an unplugged camera is answered in
FRAME_WAIT_MS = 1000  # the stream thread's wait for a frameset before it takes the device for gone
POLL_MS = 100  # the stream thread looks at closing and a recording's end this often
RETRY_S = 0.5  # between attempts to open a device that is not there


class Unavailable(RuntimeError):
    """No device, or no frames from it: the error reply says which and why."""


@dataclass(frozen=True)
class Source:
    """Which device and which streams (RealsenseSettings)."""

    serial: str | None
    playback: Path | None
    width: int
    height: int
    fps: int
    filters: tuple[str, ...] = ()


@dataclass(frozen=True)
class Description:
    intrinsics: CameraIntrinsics  # the colour stream's, from the device
    depth_scale: float  # metres per z16 unit, from the device
    device: str
    serial: str | None


@dataclass(frozen=True)
class Images:
    color: np.ndarray  # height x width x 3 uint8, RGB
    depth: np.ndarray | None  # height x width uint16 z16 units, aligned to colour
    description: Description
    stamp: float  # the colour frame's time in the host clock [s]: `frame_stamp`
    exposure_s: float | None  # the colour frame's exposure as its metadata says [s]; None where it does not


def frame_exposure(frame: rs.frame) -> float | None:
    """The frame's actual exposure [s] where its metadata carries one (a D400's colour frames do, given the
    kernel's metadata support; a recording or a software device may not)."""
    field = rs.frame_metadata_value.actual_exposure
    if not frame.supports_frame_metadata(field):
        return None
    exposure = frame.get_frame_metadata(field) / 1e6  # microseconds
    return exposure if exposure > 0 else None


def frame_stamp(frame: rs.frame, arrived: float, live: bool) -> float:
    """When `frame` was exposed, in the host clock [s]: a live device's own time where it is librealsense's
    global time (the device's clock mapped to the host's, its default on a D400); otherwise when the
    frameset arrived here (`arrived`, time.time()), a transport later. A recording played back keeps its
    recorded times, which are no time of this host."""
    if live and frame.get_frame_timestamp_domain() == rs.timestamp_domain.global_time:
        return frame.get_timestamp() / 1000.0
    return arrived


def _filters(names: tuple[str, ...]) -> list[rs.filter]:
    """librealsense's chain, in its recommended order: spatial and temporal in the disparity domain."""
    chain: list[rs.filter] = []
    smoothing = [
        rs.spatial_filter() if n == "spatial" else rs.temporal_filter() for n in ("spatial", "temporal") if n in names
    ]
    if smoothing:
        chain += [rs.disparity_transform(True), *smoothing, rs.disparity_transform(False)]
    if "hole_filling" in names:
        chain.append(rs.hole_filling_filter())
    return chain


def _same_geometry(depth: rs.video_stream_profile, color: rs.video_stream_profile) -> bool:
    """Whether depth is in the colour camera's geometry already (the same intrinsics, no offset): a
    recording of the simulator's camera, never a D4xx. rs.align would only lose pixels there (about 4 %,
    at projections that fall on exact half pixels)."""
    d, c = depth.get_intrinsics(), color.get_intrinsics()
    extrinsics = depth.get_extrinsics_to(color)
    same = [getattr(d, a) == getattr(c, a) for a in ("width", "height", "fx", "fy", "ppx", "ppy", "model")]
    return (
        all(same)
        and list(d.coeffs) == list(c.coeffs)
        and extrinsics.rotation == [1, 0, 0, 0, 1, 0, 0, 0, 1]
        and not any(extrinsics.translation)
    )


class Camera:
    """The device and its stream thread. `capture` and `description` raise Unavailable, never hang."""

    def __init__(self, source: Source, log: logging.Logger):
        self.source = source
        self.log = log
        self._changed = threading.Condition()
        self._latest: rs.composite_frame | None = None
        self._count = 0  # framesets seen since start
        self._description: Description | None = None
        self._problem = "the camera has not been opened yet"
        self._losses = 0  # times the device was lost (or not found) since start
        self._tried = False  # whether the stream thread has tried to open the device
        self._needs_align = True  # False for depth already in the colour camera's geometry
        self._closed = threading.Event()
        self._using = threading.Lock()  # held while a capture reads a frameset: the pipeline outlives it
        self._latest_at = 0.0  # the host clock when the latest frameset arrived [s]
        self._align = rs.align(rs.stream.color)
        self._thread = threading.Thread(target=self._stream, name="realsense:stream", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def wait_tried(self, timeout_s: float) -> bool:
        """Whether the first attempt to open the device is over (opened or not) within `timeout_s`."""
        with self._changed:
            return self._changed.wait_for(lambda: self._tried, timeout=timeout_s)

    def close(self) -> None:
        self._closed.set()
        self._thread.join(timeout=FRAME_WAIT_MS / 1000 + 2.0)

    def description(self) -> Description:
        with self._changed:
            if self._description is None:
                raise Unavailable(self._problem)
            return self._description

    def capture(self, depth: bool) -> Images:
        """The first frameset that arrives after this call, depth aligned to colour when asked."""
        with self._changed:
            seen, losses = self._count, self._losses
            self._changed.wait_for(lambda: self._count > seen or self._losses > losses, timeout=CAPTURE_WAIT_S)
            if self._count == seen or self._latest is None or self._description is None:
                raise Unavailable(
                    self._problem if self._description is None else f"no frame within {CAPTURE_WAIT_S:g} s"
                )
            frames, description, arrived = self._latest, self._description, self._latest_at
            self._using.acquire()  # before the stream thread may stop the pipeline
        try:
            return self._images(frames, description, depth, arrived)
        finally:
            self._using.release()

    def _images(self, frames: rs.composite_frame, description: Description, depth: bool, arrived: float) -> Images:
        color = frames.get_color_frame()
        if not color:
            raise Unavailable("the frameset has no colour frame")
        aligned = None
        if depth:
            aligned = (self._align.process(frames) if self._needs_align else frames).get_depth_frame()
            if not aligned:
                raise Unavailable("the frameset has no depth frame")
        return Images(
            color=np.asanyarray(color.get_data()).copy(),
            depth=None if aligned is None else np.asanyarray(aligned.get_data()).copy(),
            description=description,
            stamp=frame_stamp(color, arrived, live=self.source.playback is None),
            exposure_s=frame_exposure(color),
        )

    # the stream thread
    def _stream(self) -> None:
        while not self._closed.is_set():
            try:
                pipeline, filters = self._open()
            except (RuntimeError, ValueError) as exc:  # librealsense's errors, and intrinsics that are none
                self._lost(f"the camera is not available: {exc}")
                self._closed.wait(RETRY_S)
                continue
            try:
                self._run(pipeline, filters)
            except RuntimeError as exc:  # librealsense's, mid-stream: taken for a device gone
                self._lost(f"the camera failed: {exc}")
            finally:
                with self._using, contextlib.suppress(RuntimeError):  # no capture is using its frames
                    pipeline.stop()
                with self._changed:  # nothing of librealsense's outlives its pipeline here
                    self._latest = None

    def _run(self, pipeline: rs.pipeline, filters: list[rs.filter]) -> None:
        waited_ms = 0
        while not self._closed.is_set():
            arrived, frames = pipeline.try_wait_for_frames(POLL_MS)
            if not arrived:
                waited_ms += POLL_MS
                if waited_ms >= FRAME_WAIT_MS:  # unplugged or stalled
                    self._lost(f"no frames from the camera for {FRAME_WAIT_MS} ms")
                    return
                continue
            waited_ms = 0
            if self.source.playback is not None and not self.source.playback.exists():
                # its file stays open, and playing: a recording taken away is a camera unplugged
                self._lost(f"the recording {self.source.playback} is gone")
                return
            if not frames.get_color_frame() or not frames.get_depth_frame():
                continue  # a set the matcher split (a recording's first, or one it had no partner for)
            for block in filters:
                frames = block.process(frames).as_frameset()
            frames.keep()  # held past the next wait, for the capture that takes it
            with self._changed:
                self._latest, self._latest_at = frames, time.time()
                self._count += 1
                self._changed.notify_all()

    def _lost(self, problem: str) -> None:
        with self._changed:
            if self._description is not None or problem != self._problem:
                self.log.warning("%s", problem)
            self._description, self._latest, self._problem = None, None, problem
            self._losses += 1
            self._tried = True
            self._changed.notify_all()  # a capture waiting for a frame is answered now

    def _open(self) -> tuple[rs.pipeline, list[rs.filter]]:
        s = self.source
        config = rs.config()
        if s.playback is not None:
            if not s.playback.is_file():
                raise Unavailable(f"no recording at {s.playback}")
            # repeated by librealsense, not opened again at each end (a second apart for a short
            # recording: a stop after 150 s of that once ended in a double free inside librealsense)
            config.enable_device_from_file(str(s.playback), repeat_playback=True)
        elif s.serial is not None:
            config.enable_device(s.serial)
        config.enable_stream(rs.stream.depth, s.width, s.height, rs.format.z16, s.fps)
        config.enable_stream(rs.stream.color, s.width, s.height, rs.format.rgb8, s.fps)
        pipeline = rs.pipeline()
        profile = pipeline.start(config)
        try:
            description = self._describe(profile)
        except Exception:
            pipeline.stop()
            raise
        with self._changed:
            self._description, self._latest, self._tried = description, None, True
            self._changed.notify_all()
        self.log.info("streaming from %s (serial %s)", description.device, description.serial)
        return pipeline, _filters(s.filters)  # new filters: a temporal filter's history is of this stream

    def _describe(self, profile: rs.pipeline_profile) -> Description:
        device = profile.get_device()
        if device.is_playback():
            device.as_playback().set_real_time(True)  # paced as the device streamed, not as fast as the file reads
        color = profile.get_stream(rs.stream.color).as_video_stream_profile()
        depth = profile.get_stream(rs.stream.depth).as_video_stream_profile()
        self._needs_align = not _same_geometry(depth, color)
        serial = (
            device.get_info(rs.camera_info.serial_number) if device.supports(rs.camera_info.serial_number) else None
        )
        return Description(
            intrinsics=intrinsics_of(color.get_intrinsics()),
            depth_scale=float(device.first_depth_sensor().get_depth_scale()),
            device=device.get_info(rs.camera_info.name) if device.supports(rs.camera_info.name) else "RealSense",
            serial=serial,
        )
