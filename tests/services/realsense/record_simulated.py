"""`sonrt camera record` in a process whose one connected camera is the simulated one (lab's software
device, its frames pushed at 30 fps on a thread, in a loop), for test_record_command.py:

    python -m tests.services.realsense.record_simulated OUT.db3 STALL_AFTER|- [ARGS ...]

STALL_AFTER: frames pushed before the camera stops streaming (`-`: it never does)."""

from __future__ import annotations

import sys
import threading
import time

from lab.realsense_recording import FPS, SimulatedD415, render
from sonrt_tools.cli import build_parser
from sonrt_tools.commands.camera import run_record


def record_with_the_command(argv: list[str], frames_before_stall: int | None) -> int:
    """`sonrt camera record ARGV` with the simulated camera the one connected (its frames pushed at FPS
    on a thread, in a loop; after `frames_before_stall` of them, no more: a camera that stopped)."""
    frames = render(FPS)
    camera = SimulatedD415(frames[0].intrinsics)
    stop = threading.Event()

    def stream() -> None:
        number, start = 0, time.monotonic()
        while not stop.is_set() and (frames_before_stall is None or number < frames_before_stall):
            stop.wait(max(0.0, start + number / FPS - time.monotonic()))  # the stream's pace
            frame = frames[number % len(frames)]
            looped = frame.model_copy(update={"sim_time": frames[0].sim_time + number / FPS})
            camera.push(looped, number)
            number += 1

    pusher = threading.Thread(target=stream, daemon=True)
    pusher.start()
    try:
        return run_record(build_parser().parse_args(["camera", "record", *argv]), devices=lambda: [camera.device])
    finally:
        stop.set()
        pusher.join()


if __name__ == "__main__":
    stall = None if sys.argv[2] == "-" else int(sys.argv[2])
    sys.exit(record_with_the_command([sys.argv[1], *sys.argv[3:]], stall))
