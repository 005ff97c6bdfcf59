"""pylibfranka behind the driver's ports (services/franka/loop.py, gripper.py): the connection with its
version check, the realtime setting and the collision thresholds, and libfranka's exceptions turned into
RobotGone (the connection) and RobotFault (the robot stopped the motion). The only module that imports
pylibfranka."""

from __future__ import annotations

import re

import numpy as np
import pylibfranka as plf

from services.franka.description import read_robot_model
from services.franka.gripper import GripperFailed, GripperReading
from services.franka.loop import Reading, RobotFault, RobotGone

# libfranka's setCollisionBehavior: contact (lower) and collision (upper) thresholds, per joint [N m] and
# per Cartesian axis of the hand [N, N m] (x, y, z, rx, ry, rz). docs/hardware.md says why these.
CONTACT_TORQUES = [10.0, 10.0, 9.0, 9.0, 8.0, 7.0, 6.0]
COLLISION_TORQUES = [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]
CONTACT_FORCES = [10.0, 10.0, 10.0, 12.5, 12.5, 12.5]
COLLISION_FORCES = [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]

LIBFRANKA = "0.21.3"  # the pylibfranka this driver is built and tested with (constraints.txt)
COMPATIBILITY = "https://frankarobotics.github.io/docs/compatibility.html"
_VERSIONS = re.compile(r"server version:?\s*(\d+).*?library version:?\s*(\d+)", re.IGNORECASE | re.DOTALL)


def version_error(message: str) -> str | None:
    """A clear message for libfranka's incompatible-version error (None for any other error)."""
    found = _VERSIONS.search(message)
    if found is None:
        return None
    server, library = found.groups()
    return (
        f"the robot speaks libfranka protocol version {server}, this pylibfranka {LIBFRANKA} speaks version "
        f"{library}: install the pylibfranka (libfranka) release that matches the robot's system version "
        f"(Franka's compatibility table: {COMPATIBILITY}), or update the robot's system image"
    )


def _reading(state, success_rate: bool = False) -> Reading:
    return Reading(
        q=np.array(state.q),
        dq=np.array(state.dq),
        time_s=state.time.to_sec(),
        success_rate=float(state.control_command_success_rate) if success_rate else 1.0,
        contacts=tuple(f"joint {j + 1}" for j, c in enumerate(state.joint_contact) if c)
        + (("hand",) if any(state.cartesian_contact) else ()),
    )


class _Motion:
    def __init__(self, control):
        self._control = control

    def read(self) -> tuple[Reading, float]:
        try:
            state, duration = self._control.readOnce()
        except plf.NetworkException as exc:
            raise RobotGone(str(exc)) from exc
        except plf.ControlException as exc:
            raise RobotFault(str(exc)) from exc
        return _reading(state, success_rate=True), duration.to_sec()

    def write(self, q: np.ndarray, finished: bool) -> None:
        command = plf.JointPositions(q.tolist())
        command.motion_finished = finished
        try:
            self._control.writeOnce(command)
        except plf.NetworkException as exc:
            raise RobotGone(str(exc)) from exc
        except plf.ControlException as exc:
            raise RobotFault(str(exc)) from exc


class FrankaRobot:
    """The arm through pylibfranka: connected, version-checked and configured on construction, with the
    model the robot gave (`model_urdf`), read just before."""

    def __init__(self, host: str, realtime: str):
        config = plf.RealtimeConfig.kEnforce if realtime == "enforce" else plf.RealtimeConfig.kIgnore
        try:
            self.model_urdf = read_robot_model(host)
        except ConnectionError as exc:
            raise ConnectionError(version_error(str(exc)) or str(exc)) from exc
        try:
            self._robot = plf.Robot(host, config)
        except Exception as exc:
            clear = version_error(str(exc))
            raise ConnectionError(clear or f"cannot connect to the robot at {host}: {exc}") from exc
        self._robot.set_collision_behavior(CONTACT_TORQUES, COLLISION_TORQUES, CONTACT_FORCES, COLLISION_FORCES)

    def read(self) -> Reading:
        try:
            return _reading(self._robot.read_once())
        except Exception as exc:  # after a lost connection pylibfranka raises RuntimeError("Net Exception")
            raise RobotGone(str(exc)) from exc

    def start_motion(self) -> _Motion:
        try:
            return _Motion(self._robot.start_joint_position_control(plf.ControllerMode.JointImpedance))
        except plf.NetworkException as exc:
            raise RobotGone(str(exc)) from exc
        except plf.ControlException as exc:
            raise RobotFault(str(exc)) from exc

    def recover(self) -> None:
        try:
            self._robot.automatic_error_recovery()
        except plf.NetworkException as exc:
            raise RobotGone(str(exc)) from exc

    def close(self) -> None:
        del self._robot


class FrankaHand:
    """The Franka hand through pylibfranka's Gripper (its calls block: gripper.py runs them on a thread)."""

    def __init__(self, host: str):
        try:
            self._gripper = plf.Gripper(host)
        except Exception as exc:
            clear = version_error(str(exc))
            raise GripperFailed(clear or f"cannot connect to the gripper at {host}: {exc}") from exc

    def read(self) -> GripperReading:
        state = self._gripper.read_once()
        return GripperReading(width=state.width, grasped=state.is_grasped, time_s=state.time.to_sec())

    def move(self, width: float, speed: float) -> bool:
        return self._call(lambda: self._gripper.move(width, speed))

    def grasp(self, width: float, speed: float, force: float, inner: float, outer: float) -> bool:
        return self._call(lambda: self._gripper.grasp(width, speed, force, inner, outer))

    @staticmethod
    def _call(command) -> bool:
        try:
            return bool(command())
        except plf.CommandException:  # a grasp that found nothing (franky-sim answers kFail, a hand False)
            return False
        except plf.NetworkException as exc:
            raise GripperFailed(f"the gripper is gone: {exc}") from exc
