"""Recorder benchmark, in-process: what recording costs per message and per job, on real messages
(a seeded layout, real ruckig motions in MuJoCo, real renders, perception on them).

Prints: cost per 100 Hz arm state (plots every state, the robot posed at 20 Hz), per camera frame
(RGB + depth + pose), per detections and masks message, the sim-time rate the recorder keeps up
with on one core, and the recording's size per frame and per sim second of arm motion. Then what
many jobs leave behind: the process's threads, open descriptors and RSS after every 100 recordings
(each one frame and a second of arm state), beside their ratio to the first 100's.

Run: .venv/bin/python bench/recorder.py [--recordings 500]   (from the repository root)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_ANALYTICS", "0")

from schemas.arm import ArmState  # noqa: E402
from schemas.settings import RecorderSettings  # noqa: E402
from services.recorder.recorder import CellRecorder  # noqa: E402
from sonrt.config import load_cell_config  # noqa: E402
from tests.services.recorder.conftest import job_events, scanned  # noqa: E402

REPEAT = 20  # the scan's messages are recorded this many times


def timed(call, items) -> list[float]:
    samples = []
    for item in items:
        start = time.perf_counter()
        call(item)
        samples.append(time.perf_counter() - start)
    return samples


def many_recordings(cell, job, count: int) -> None:
    """Threads, descriptors and RSS after every 100 of `count` recordings, and each as a ratio to the first 100's."""
    process = psutil.Process()
    with tempfile.TemporaryDirectory(prefix="sonrt-bench-recorder-") as directory:
        recorder = CellRecorder(cell, Path(directory), RecorderSettings(linger_s=0.0))
        first = None
        print(f"{'recordings':>10} {'threads':>8} {'fds':>5} {'RSS MB':>8}   vs the first 100: threads  fds   RSS")
        for i in range(1, count + 1):
            events = job_events(f"many{i}", ["queued", "scanning", "succeeded"])
            recorder.on_event(events[0])
            for state in job.states[:100]:
                recorder.on_arm_state(state)
            recorder.on_camera_frame(job.frames[0])
            recorder.on_event(events[1])
            recorder.expire().unlink()  # a thousand 10 MB files would only measure the disk
            if i % 100 == 0:
                now = process.num_threads(), process.num_fds(), process.memory_info().rss / 1e6
                first = first or now
                ratios = "  ".join(f"{a / b:5.2f}" for a, b in zip(now, first))
                print(f"{i:>10} {now[0]:>8} {now[1]:>5} {now[2]:>8.1f}                     {ratios}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recordings", type=int, default=500, help="recordings for the threads and RSS figures")
    args = parser.parse_args()
    cell = load_cell_config()
    job = scanned._get_wrapped_function()(cell)  # the recorder tests' fixture: two views of G B _ / R _ _
    directory = Path(tempfile.mkdtemp(prefix="sonrt-bench-recorder-"))
    recorder = CellRecorder(cell, directory, RecorderSettings(linger_s=0.0))
    events = job_events("bench", ["queued", "scanning", "succeeded"])
    recorder.on_event(events[0])

    span = job.states[-1].sim_time - job.states[0].sim_time + 0.01
    states = [
        ArmState(q=s.q, dq=s.dq, gripper_width=s.gripper_width, sim_time=s.sim_time + i * span)
        for i in range(REPEAT)
        for s in job.states
    ]
    state_s = timed(recorder.on_arm_state, states)
    frame_s = timed(recorder.on_camera_frame, job.frames * REPEAT)
    detections_s = timed(recorder.on_detections, job.detections * REPEAT)
    masks_s = timed(recorder.on_masks, job.masks * REPEAT)
    recorder.on_event(events[1])
    path = recorder.expire()
    size = path.stat().st_size

    mean_state = statistics.fmean(state_s)
    print(
        f"arm state:   {mean_state * 1e6:7.0f} us mean, {max(state_s) * 1e3:5.1f} ms max ({len(states)} states, 100 Hz)"
    )
    print(f"             keeps up with {0.01 / mean_state:5.1f}x real time of arm state on one core")
    print(f"camera frame: {statistics.fmean(frame_s) * 1e3:6.1f} ms mean (640x480 RGB + depth, FK pose)")
    print(f"detections:   {statistics.fmean(detections_s) * 1e3:6.2f} ms mean")
    print(f"masks:        {statistics.fmean(masks_s) * 1e3:6.2f} ms mean (segmentation layer + segment boxes)")
    frames = len(job.frames) * REPEAT
    frame_bytes = 640 * 480 * (3 + 4)
    print(f"recording:    {size / 1e6:6.1f} MB for {frames} frames and {len(states) / 100:.1f} s of arm state")
    print(f"              about {frame_bytes / 1e6:.1f} MB per frame (raw RGB + float depth) dominate it")
    path.unlink()
    directory.rmdir()
    print()
    many_recordings(cell, job, args.recordings)


if __name__ == "__main__":
    main()
