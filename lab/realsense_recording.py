"""A librealsense recording of the simulated wrist camera, for the RealSense driver's tests without
hardware: frames rendered by the simulator's camera (services/sim_arm/camera.py) are pushed through a
librealsense `software_device` (depth z16 and colour rgb8 sensors at the simulator's intrinsics and
timestamps) that `rs.recorder` wraps, into a rosbag2 .db3 file the driver plays back
(SONRT_REALSENSE_PLAYBACK).

The recorder finishes writing after it is released, on a thread of its own; a process's exit waits for
it. So record in a child process, and read the file once that has exited:

    python -m lab.realsense_recording OUT.db3 [FRAMES]   # prints the frames' sim times, as JSON
    python -m lab.realsense_recording OUT.db3 --scans N  # the scan views of N seeded layouts; prints
                                                         # each view and what perception read on it

`lab/realsense_scans.py` reads a scan recording back and compares.

Sim-only: it drives `Simulator` directly, so no service imports it.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pyrealsense2 as rs

from schemas.arm import CameraFrame, CameraIntrinsics, CaptureRequest
from schemas.settings import SimSettings
from services.sim_arm.simulator import Simulator

DEPTH_UNITS = 0.001  # metres per z16 unit, a D4xx's default
BASELINE_MM = 55.0  # a D415's: makes the depth sensor a stereo one (librealsense's disparity filters need it)
FPS = 30
DEVICE = "Intel RealSense D415 (simulated)"
SERIAL = "SIM0000415"


def render(count: int) -> list[CameraFrame]:
    """`count` frames of the simulated camera at home over the shelf, 1/FPS of sim time apart (a capture
    waits one frame period)."""
    sim = Simulator(settings=SimSettings(camera_frame_period_s=1.0 / FPS))
    try:
        sim.reset(seed=0)
        return [sim.capture(CaptureRequest(depth=True)) for _ in range(count)]
    finally:
        sim.close()


def z16(depth_m: np.ndarray) -> np.ndarray:
    """Metres as a D4xx's raw units (0 stays 0: no depth)."""
    return np.clip(np.rint(depth_m / DEPTH_UNITS), 0, np.iinfo(np.uint16).max).astype(np.uint16)


def _intrinsics(k: CameraIntrinsics) -> rs.intrinsics:
    out = rs.intrinsics()
    out.width, out.height, out.fx, out.fy, out.ppx, out.ppy = k.width, k.height, k.fx, k.fy, k.cx, k.cy
    out.model, out.coeffs = rs.distortion.none, [0.0] * 5
    return out


class SimulatedD415:
    """A software_device with a depth and a colour sensor, the depth rendered aligned to colour (one
    set of intrinsics, identity extrinsics)."""

    def __init__(self, k: CameraIntrinsics):
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.name, DEVICE)
        self.device.register_info(rs.camera_info.serial_number, SERIAL)
        self.device.register_info(rs.camera_info.product_line, "D400")
        self.sensors, self.profiles = {}, {}
        for name, stream, fmt, bpp, uid in (
            ("Stereo Module", rs.stream.depth, rs.format.z16, 2, 0),
            ("RGB Camera", rs.stream.color, rs.format.rgb8, 3, 1),
        ):
            sensor = self.device.add_sensor(name)
            video = rs.video_stream()
            video.type, video.index, video.uid = stream, 0, uid
            video.width, video.height, video.fps, video.bpp, video.fmt = k.width, k.height, FPS, bpp, fmt
            video.intrinsics = _intrinsics(k)
            self.profiles[name] = sensor.add_video_stream(video).as_video_stream_profile()
            self.sensors[name] = sensor
        depth = self.sensors["Stereo Module"]
        depth.add_read_only_option(rs.option.depth_units, DEPTH_UNITS)
        depth.add_read_only_option(rs.option.stereo_baseline, BASELINE_MM)
        same = rs.extrinsics()
        same.rotation, same.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0, 0.0, 0.0]
        self.profiles["Stereo Module"].register_extrinsics_to(self.profiles["RGB Camera"], same)
        self.device.create_matcher(rs.matchers.dlr_c)

    def push(self, frame: CameraFrame, number: int) -> None:
        k = frame.intrinsics
        assert frame.depth is not None
        images = {
            "Stereo Module": z16(np.frombuffer(frame.depth, "<f4").reshape(k.height, k.width)),
            "RGB Camera": np.frombuffer(frame.rgb, np.uint8).reshape(k.height, k.width, 3),
        }
        for name, pixels in images.items():
            video = rs.software_video_frame()
            video.pixels, video.bpp = pixels, pixels.itemsize * (pixels.shape[2] if pixels.ndim == 3 else 1)
            video.stride = video.bpp * k.width
            video.timestamp, video.domain = frame.sim_time * 1000.0, rs.timestamp_domain.global_time
            video.frame_number, video.profile = number, self.profiles[name]
            if name == "Stereo Module":
                video.depth_units = DEPTH_UNITS
            self.sensors[name].on_video_frame(video)


def scan_views(layouts: int) -> tuple[list[CameraFrame], list[dict]]:
    """The frames of every row's view of `layouts` seeded layouts (seeds 0..layouts-1), as the executive
    scans them, and for each: its seed and row, what perception read on it and the layout's truth."""
    from lab.scanning import move_to, view_poses
    from services.perception.pipeline import Perception
    from services.perception.segmentation import load_color_dictionary
    from sonrt.config import load_cell_config

    cell = load_cell_config()
    perception = Perception(cell, load_color_dictionary())
    sim = Simulator(cell, SimSettings.ideal())
    frames, views = [], []
    try:
        for seed in range(layouts):
            sim.reset(seed=seed)
            truth = sim.truth()
            for row, pose in enumerate(view_poses(cell)):
                move_to(sim, pose)
                frame = sim.capture(CaptureRequest(depth=True))
                result, scan = perception.process(frame, rows=[row])
                frames.append(frame)
                views.append(
                    {
                        "seed": seed,
                        "row": row,
                        "q": frame.q,
                        "sim_time": frame.sim_time,
                        "tokens": {str(slot): token for slot, token in sorted(scan.tokens.items())},
                        "detections": [[d.cls, *d.position_base] for d in result.detections],
                        "truth": [[b.color, b.slot, *b.position] for b in truth.books if b.slot is not None],
                    }
                )
        return frames, views
    finally:
        sim.close()


def record(path: Path, frames: list[CameraFrame]) -> None:
    """Record `frames` at FPS (the recording's pace is the one played back), each at its sim time [ms]."""
    camera = SimulatedD415(frames[0].intrinsics)
    recorder = rs.recorder(str(path), camera.device)
    sensors = {s.get_info(rs.camera_info.name): s for s in recorder.query_sensors()}
    sync = rs.syncer()
    for name, sensor in sensors.items():
        sensor.open(camera.profiles[name])
        sensor.start(sync)
    start = time.monotonic()
    for number, frame in enumerate(frames):
        time.sleep(max(0.0, start + number / FPS - time.monotonic()))  # the stream's pace, not a wait for anything
        camera.push(frame, number)
        while sync.poll_for_frames():  # drained: the recorder writes what the sensors give it
            pass
    for sensor in sensors.values():
        sensor.stop()
        sensor.close()


if __name__ == "__main__":
    out = Path(sys.argv[1])
    if len(sys.argv) > 3 and sys.argv[2] == "--scans":
        scanned, described = scan_views(int(sys.argv[3]))
        record(out, scanned)
        print(json.dumps(described))
    else:
        rendered = render(int(sys.argv[2]) if len(sys.argv) > 2 else 30)
        record(out, rendered)
        print(json.dumps([frame.sim_time for frame in rendered]))
