"""`sonrt camera record` on the simulated camera as the one connected (record_simulated.py: a
software_device, its frames pushed at 30 fps), and its refusals with no camera at all. The
recording is read with rosbags, a reader written elsewhere."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

from rosbags.rosbag2 import Reader

from tests.conftest import SONRT

ROOT = Path(__file__).resolve().parents[3]


def record_simulated(out: Path, stall_after: int | None, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tests.services.realsense.record_simulated", str(out), str(stall_after or "-"), *args],
        cwd=ROOT,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
        capture_output=True,
        text=True,
        timeout=120,
    )


def images_in(path: Path) -> Counter[str]:
    counts: Counter[str] = Counter()
    with Reader(path) as reader:
        for connection, _, _ in reader.messages():
            stream = re.search(r"/(Depth|Color)_0/image/data", connection.topic)
            if stream:
                counts[stream[1]] += 1
    return counts


def test_a_second_of_the_camera_is_recorded_for_playback(tmp_path):
    out = tmp_path / "bench.db3"
    done = record_simulated(out, None, "--seconds", "1")
    assert done.returncode == 0, done.stderr
    assert re.search(
        r"30 depth, 30 color frames of Intel RealSense D415 \(simulated\) \(serial SIM0000415\)", done.stdout
    )
    assert f"SONRT_REALSENSE_PLAYBACK={out}" in done.stdout
    counts = images_in(out)
    assert counts["Depth"] >= 30 and counts["Color"] >= 30, counts


def test_a_camera_that_stops_streaming_ends_the_recording_with_the_reason(tmp_path):
    done = record_simulated(tmp_path / "stalled.db3", 10, "--seconds", "2")
    assert done.returncode == 1
    assert re.search(r"no (depth|color).* frame for 2 s .*the camera stopped", done.stderr), done.stderr


def run_sonrt(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(SONRT + list(args), capture_output=True, text=True, timeout=60)


def test_with_no_camera_connected_it_says_so(tmp_path):
    done = run_sonrt("camera", "record", str(tmp_path / "none.db3"), "--seconds", "1")
    assert done.returncode == 1
    assert "no RealSense is connected" in done.stderr


def test_bad_arguments_are_refused_before_any_camera_is_looked_for(tmp_path):
    for args, reason in (
        ([str(tmp_path / "x.bag")], "records to a .db3 file"),
        ([str(tmp_path / "missing" / "x.db3")], "no folder"),
        ([str(tmp_path / "x.db3"), "--fps", "25"], "fps: Input should be 6, 15, 30, 60 or 90"),
        ([str(tmp_path / "x.db3"), "--seconds", "0"], "--seconds must be positive"),
        ([str(tmp_path / "x.db3"), "--serial", "bad serial!"], "serial: String should match pattern"),
    ):
        done = run_sonrt("camera", "record", *args)
        assert done.returncode == 2, (args, done.stderr)
        assert reason in done.stderr, (args, done.stderr)
