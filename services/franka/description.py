"""The robot's URDF as it gives it at connect (libfranka's `Robot::getRobotModel`).

pylibfranka 0.21 binds no getter for it; franky-control (libfranka 0.21 through pybind11) does, as
`Robot.model_urdf`. The two bind libfranka's types under the same pybind11 names, so one process cannot
import both: franky reads the model in a process of its own, before pylibfranka connects. It only connects
and reads (no motion, so no realtime needed)."""

from __future__ import annotations

import subprocess
import sys

from schemas.arm import ArmModel

READ_MODEL = (
    "import sys, franky; "
    "sys.stdout.write(franky.Robot(sys.argv[1], realtime_config=franky.RealtimeConfig.Ignore).model_urdf)"
)
READ_TIMEOUT_S = 30.0  # franky's connect and read take 0.6 s on loopback


class ModelUnread(ConnectionError):
    """The robot gave no model (it is not reachable, or what it gave is not a URDF)."""


def read_robot_model(host: str) -> str:
    """The URDF the robot at `host` gives; ModelUnread with the robot's own words when it gives none."""
    try:
        done = subprocess.run(
            [sys.executable, "-c", READ_MODEL, host], capture_output=True, text=True, timeout=READ_TIMEOUT_S
        )
    except subprocess.TimeoutExpired as exc:
        raise ModelUnread(f"the robot at {host} gave no model in {READ_TIMEOUT_S:.0f} s") from exc
    if done.returncode != 0:
        said = (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
        raise ModelUnread(f"cannot read the robot's model at {host}: {said}")
    urdf = done.stdout
    if "<robot" not in urdf or len(urdf) > ArmModel.MAX_CHARS:
        raise ModelUnread(f"the robot at {host} gave a model that is not a URDF ({len(urdf)} characters)")
    return urdf
