"""A RealSense device recorded to a file the driver plays back (`sonrt camera record`): librealsense's
recorder wraps the device, its depth (z16) and colour (rgb8) sensors stream at the driver's size and rate,
and the recording ends after a number of framesets of each, or with an error when the device stops giving
frames. The file is librealsense's rosbag2 `.db3`; the recorder finishes writing it once released, so a
process that records should exit (or drop every reference) before another one reads it.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pyrealsense2 as rs

from services.realsense.device import Unavailable

STALL_S = 2.0  # no frame from a stream this long: the device is taken for gone


@dataclass(frozen=True)
class Recorded:
    path: Path
    device: str
    serial: str
    frames: dict[str, int]  # per stream ("depth", "color"), as the recorder got them


def connected_devices() -> list[rs.device]:
    return list(rs.context().query_devices())


def find_device(devices: list[rs.device], serial: str | None) -> rs.device:
    """The device with `serial`, or the one connected; Unavailable names what is there otherwise."""
    serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
    if serial is None:
        if not devices:
            raise Unavailable("no RealSense is connected (on a USB 3 port, with the udev rules of docs/hardware.md?)")
        if len(devices) > 1:
            raise Unavailable(
                f"{len(devices)} RealSense cameras are connected ({', '.join(serials)}): name one's serial"
            )
        return devices[0]
    if serial not in serials:
        raise Unavailable(f"no RealSense with serial {serial}; connected: {', '.join(serials) or 'none'}")
    return devices[serials.index(serial)]


def check_output(path: Path) -> None:
    """ValueError unless librealsense can record to `path`."""
    if path.suffix != ".db3":
        raise ValueError(f"librealsense records to a .db3 file, not {path.name}")
    if not path.parent.is_dir():
        raise ValueError(f"no folder {path.parent} to record into")


def _profile(sensor: rs.sensor, stream: rs.stream, fmt: rs.format, width: int, height: int, fps: int):
    for profile in sensor.get_stream_profiles():
        video = profile.as_video_stream_profile()
        if (profile.stream_type(), profile.format(), profile.fps()) == (stream, fmt, fps) and (
            video.width(),
            video.height(),
        ) == (width, height):
            return profile
    return None


def record(
    device: rs.device, path: Path, width: int, height: int, fps: int, framesets: int, stall_s: float = STALL_S
) -> Recorded:
    """Record `framesets` depth and colour images of `device` to `path` (.db3: librealsense insists)."""
    check_output(path)
    if framesets < 1:
        raise ValueError(f"record at least one frameset, not {framesets}")
    recorder = rs.recorder(str(path), device)
    wanted = {"depth": (rs.stream.depth, rs.format.z16), "color": (rs.stream.color, rs.format.rgb8)}
    started: list[rs.sensor] = []
    counts = {name: 0 for name in wanted}
    last = {name: time.monotonic() for name in wanted}  # each stream's latest frame (or its start)
    changed = threading.Condition()

    def counter(name: str):
        def on_frame(_frame: rs.frame) -> None:
            with changed:
                counts[name] += 1
                last[name] = time.monotonic()
                changed.notify_all()

        return on_frame

    try:
        for name, (stream, fmt) in wanted.items():
            chosen = next(
                ((s, p) for s in recorder.query_sensors() if (p := _profile(s, stream, fmt, width, height, fps))),
                None,
            )
            if chosen is None:
                raise Unavailable(f"the camera has no {name} stream {fmt} at {width}x{height}, {fps} fps")
            sensor, profile = chosen
            sensor.open(profile)
            sensor.start(counter(name))
            started.append(sensor)
        with changed:
            while min(counts.values()) < framesets:
                behind = [n for n in counts if counts[n] < framesets]
                quiet_s = time.monotonic() - min(last[n] for n in behind)
                if quiet_s >= stall_s:
                    stalled = [n for n in behind if time.monotonic() - last[n] >= stall_s]
                    raise Unavailable(
                        f"no {' or '.join(stalled)} frame for {stall_s:g} s (got {counts}): the camera stopped"
                    )
                changed.wait(timeout=stall_s - quiet_s)
            frames = dict(counts)
    finally:
        for sensor in started:
            sensor.stop()
            sensor.close()
    return Recorded(
        path=path,
        device=device.get_info(rs.camera_info.name),
        serial=device.get_info(rs.camera_info.serial_number),
        frames=frames,
    )
