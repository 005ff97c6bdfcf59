"""Perception on the simulated scans played back through librealsense, against perception on the
simulator's own frames (lab/realsense_recording.py `--scans` recorded them and said what it read).

The recording is read with librealsense's playback, not in real time, straight from its sensors (a
pipeline drops frames when its reader falls behind, and may pair a depth image with the previous colour
one), every image kept by its timestamp, and turned into the contract's frames by the driver's own
conversion (services/realsense/frames.py). Shared
by the RealSense tests and bench/realsense.py. Sim-only: it reads the simulator's truth.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyrealsense2 as rs

from lab.realsense_recording import FPS
from lab.scanning import MATCH_RADIUS  # a detection this close to a book of its class is that book
from schemas.arm import CameraFrame
from schemas.settings import RealsenseSettings
from services.perception.pipeline import Perception
from services.perception.segmentation import load_color_dictionary
from services.realsense.frames import camera_frame, intrinsics_of
from sonrt.config import load_cell_config

ROOT = Path(__file__).resolve().parents[1]


def record_scans(path: Path, layouts: int, timeout_s: float = 300.0) -> list[dict]:
    """Record the scan views of `layouts` seeded layouts in a child process (the recorder has finished
    writing when it exits); what lab/realsense_recording.py says of each view."""
    done = subprocess.run(
        [sys.executable, "-m", "lab.realsense_recording", str(path), "--scans", str(layouts)],
        cwd=ROOT,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    if done.returncode != 0:
        raise RuntimeError(f"the scan recording failed ({done.returncode}): {done.stderr[-3000:]}")
    return json.loads(done.stdout.splitlines()[-1])


def played_back(path: Path, views: list[dict], timeout_s: float = 60.0) -> list[CameraFrame]:
    """The frame of each view, as the recording plays it back, in the views' order."""
    device = rs.context().load_device(str(path))
    playback = device.as_playback()
    playback.set_real_time(False)  # as fast as the callbacks take the frames; none is dropped
    depth_scale = float(device.first_depth_sensor().get_depth_scale())
    images: dict[str, dict[int, np.ndarray]] = {"depth": {}, "color": {}}
    intrinsics = None
    arrived = threading.Condition()

    def keep(frame: rs.frame) -> None:
        stream = "depth" if frame.get_profile().stream_type() == rs.stream.depth else "color"
        with arrived:
            images[stream].setdefault(round(frame.get_timestamp()), np.asanyarray(frame.get_data()).copy())
            arrived.notify_all()

    sensors = device.query_sensors()
    for sensor in sensors:
        profiles = sensor.get_stream_profiles()
        for profile in profiles:
            if profile.stream_type() == rs.stream.color:
                intrinsics = intrinsics_of(profile.as_video_stream_profile().get_intrinsics())
        sensor.open(profiles)
        sensor.start(keep)
    try:
        with arrived:
            if not arrived.wait_for(lambda: min(map(len, images.values())) >= len(views), timeout=timeout_s):
                raise AssertionError(
                    f"the playback gave {[len(v) for v in images.values()]} images of {len(views)} views"
                )
    finally:
        for sensor in sensors:
            sensor.stop()
            sensor.close()
    assert intrinsics is not None, "the recording has no colour stream"
    frames = []
    for number, view in enumerate(views):
        stamp = round(view["sim_time"] * 1000.0)
        if stamp not in images["depth"] or stamp not in images["color"]:
            raise AssertionError(f"view {number} (t={stamp} ms): not in the playback")
        color, depth = images["color"][stamp], images["depth"][stamp]
        frames.append(
            camera_frame(
                color,
                depth,
                depth_scale,
                intrinsics,
                view["q"],
                view["sim_time"],
                number,
                view["sim_time"],
                frame_period_s=1.0 / FPS,
                exposure_s=RealsenseSettings().exposure_s,
            )
        )
    return frames


@dataclass(frozen=True)
class ViewComparison:
    seed: int
    row: int
    same_tokens: bool  # the row's slots read the same on both paths
    offsets: list[float]  # per book seen: |played-back - simulator's own| position [m]
    errors_played: list[float]  # per book of the row: |played-back - truth| [m]
    errors_own: list[float]  # per book of the row: |simulator's own - truth| [m]


def _nearest(cls: str, position: np.ndarray, detections: list[list]) -> np.ndarray | None:
    near = [
        np.array(d[1:]) for d in detections if d[0] == cls and np.linalg.norm(np.array(d[1:]) - position) < MATCH_RADIUS
    ]
    return min(near, key=lambda p: float(np.linalg.norm(p - position))) if near else None


def compare(frames: list[CameraFrame], views: list[dict]) -> list[ViewComparison]:
    """Perception on each played-back frame, against what it read on the simulator's own."""
    cell = load_cell_config()
    perception = Perception(cell, load_color_dictionary())
    out = []
    for frame, view in zip(frames, views):
        result, scan = perception.process(frame, rows=[view["row"]])
        played = [[d.cls, *d.position_base] for d in result.detections]
        tokens = {str(slot): token for slot, token in sorted(scan.tokens.items())}
        offsets = []
        for own in view["detections"]:
            match = _nearest(own[0], np.array(own[1:]), played)
            offsets.append(float(np.linalg.norm(match - np.array(own[1:]))) if match is not None else np.inf)
        if len(played) != len(view["detections"]):
            offsets.append(np.inf)  # a book seen on one path only
        in_row = [b for b in view["truth"] if cell.shelf.slot_row_col(b[1])[0] == view["row"]]
        errors = {}
        for name, detections in (("played", played), ("own", view["detections"])):
            errors[name] = []
            for book in in_row:
                match = _nearest(book[0], np.array(book[2:]), detections)
                errors[name].append(float(np.linalg.norm(match - np.array(book[2:]))) if match is not None else np.inf)
        out.append(
            ViewComparison(
                seed=view["seed"],
                row=view["row"],
                same_tokens=tokens == view["tokens"],
                offsets=offsets,
                errors_played=errors["played"],
                errors_own=errors["own"],
            )
        )
    return out
