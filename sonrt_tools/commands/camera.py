"""`sonrt camera record`: a RealSense recorded to a file, for the driver to play back later
(SONRT_REALSENSE_PLAYBACK). The first thing to do with a camera on the bench: it shows the device streams
at the driver's settings, and gives the tests and perception a real recording to run on."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path


def run_record(args: argparse.Namespace, devices: Callable[[], list] | None = None) -> int:
    """`devices`: what lists the cameras to choose from (default: librealsense's, the ones plugged in; a
    test's simulated camera is not among them: librealsense 2.59 lists no software device)."""
    import pydantic

    from schemas.settings import RealsenseSettings
    from services.realsense.device import Unavailable
    from services.realsense.record import check_output, connected_devices, find_device, record

    try:
        settings = RealsenseSettings(
            **{
                k: v
                for k, v in (("serial", args.serial), ("width", args.width), ("height", args.height), ("fps", args.fps))
                if v is not None
            }
        )
    except pydantic.ValidationError as exc:
        error = exc.errors(include_url=False)[0]
        print(f"sonrt camera record: {'.'.join(map(str, error['loc']))}: {error['msg']}", file=sys.stderr)
        return 2
    try:
        check_output(args.out)
        if args.seconds <= 0:
            raise ValueError(f"--seconds must be positive, not {args.seconds}")
    except ValueError as exc:
        print(f"sonrt camera record: {exc}", file=sys.stderr)
        return 2
    try:
        device = find_device((devices or connected_devices)(), settings.serial)
        done = record(
            device, args.out, settings.width, settings.height, settings.fps, max(1, round(args.seconds * settings.fps))
        )
    except (Unavailable, ValueError) as exc:
        print(f"sonrt camera record: {exc}", file=sys.stderr)
        return 1
    counts = ", ".join(f"{n} {stream}" for stream, n in done.frames.items())
    print(f"sonrt camera record: {counts} frames of {done.device} (serial {done.serial}) to {done.path}")
    print(f"play it back: SONRT_REALSENSE_PLAYBACK={done.path} sonrt run realsense")
    return 0


def add_camera_command(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("camera", help="the RealSense camera: record it for later playback")
    camera = p.add_subparsers(dest="camera_command", required=True)
    q = camera.add_parser("record", help="record depth and colour to a .db3 file the driver plays back")
    q.add_argument("out", type=Path, help="the recording to write (.db3)")
    q.add_argument("--seconds", type=float, default=3.0, help="how long to record (default 3)")
    q.add_argument("--serial", help="the camera's serial number (default SONRT_REALSENSE_SERIAL, or the one connected)")
    q.add_argument("--width", type=int, help="default SONRT_REALSENSE_WIDTH (640)")
    q.add_argument("--height", type=int, help="default SONRT_REALSENSE_HEIGHT (480)")
    q.add_argument("--fps", type=int, help="default SONRT_REALSENSE_FPS (30)")
    q.set_defaults(func=run_record)
    return p
