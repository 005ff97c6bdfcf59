"""The one place that loads the Franka arm model (example-robot-data's Panda URDF), and each robot's limits.

Pinocchio (motion, perception) and MuJoCo (sim_arm) both start from `panda.urdf`, so the
simulator and the planner share kinematics by construction. The FR3 has the same kinematics (its URDF's
hand and TCP frames match the Panda's to 1e-15 m: tests/sonrt/test_robot_model.py); what a cell's `robot`
(cell.yaml) changes is the limits, `ROBOT_LIMITS`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, get_args

import numpy as np

from schemas.config import Robot

if TYPE_CHECKING:  # imported where used: each service loads only the one it needs
    import mujoco
    import pinocchio as pin

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
TOOL_FRAME = "panda_hand_tcp"  # between the fingertips, 10.34 cm beyond the hand flange
HAND_FRAME = "panda_hand"

# Official Franka Panda limits (rad, rad/s, rad/s^2, rad/s^3).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
V_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
A_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
J_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
# Franka's Cartesian limits of the hand's translation: velocity m/s, acceleration m/s^2, jerk m/s^3.
TOOL_LIMITS = (1.7, 13.0, 6500.0)
GRIPPER_MAX_WIDTH = 0.08  # m, 80 mm stroke
GRIPPER_MAX_FORCE = 70.0  # N, continuous

# Franka Research 3 (FR3): Franka's "Robot and interface specifications", section "Limits for Franka
# Research 3" (https://frankarobotics.github.io/docs/control_parameters.html#limits-for-franka-research-3),
# as libfranka 0.21.3 applies them (include/franka/rate_limiting.h). Rad, rad/s, rad/s^2, rad/s^3.
FR3_Q_MIN = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
FR3_Q_MAX = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
FR3_V_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])
FR3_A_MAX = np.full(7, 10.0)
FR3_J_MAX = np.full(7, 5000.0)
# The FR3 slows down near its position limits: per joint, the velocity it allows towards the upper limit is
# min(v_max, max(0, -offset + sqrt(max(0, k * (upper - q))))) and towards the lower one the mirror image with
# `lower` (libfranka's computeUpperLimitsJointVelocity / computeLowerLimitsJointVelocity; k is twice the
# documented braking deceleration). Columns: offset [rad/s], k [rad/s^2], upper [rad], lower [rad].
FR3_VELOCITY_ENVELOPE = np.array(
    [
        [0.30, 12.0, 2.75010, -2.75010],
        [0.20, 5.17, 1.79180, -1.79180],
        [0.20, 7.00, 2.90650, -2.90650],
        [0.30, 8.00, -0.14580, -3.04810],
        [0.35, 34.0, 2.81010, -2.81010],
        [0.35, 11.0, 4.52050, 0.54092],
        [0.35, 34.0, 3.01960, -3.01960],
    ]
)


def fr3_velocity_limits(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The FR3's lowest and highest joint velocity at positions `q` (... x 7) [rad/s]: (lower <= 0, upper >= 0)."""
    offset, k, upper, lower = FR3_VELOCITY_ENVELOPE.T
    up = np.minimum(FR3_V_MAX, np.maximum(0.0, -offset + np.sqrt(np.maximum(0.0, k * (upper - q)))))
    down = np.maximum(-FR3_V_MAX, np.minimum(0.0, offset - np.sqrt(np.maximum(0.0, k * (q - lower)))))
    return down, up


@dataclass(frozen=True)
class JointLimits:
    """One arm's joint limits, for code that serves either arm (a driver's refusals)."""

    name: str
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    position_dependent_velocity: bool = False

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lowest and highest velocity allowed at positions `q` (... x 7)."""
        if self.position_dependent_velocity:
            return fr3_velocity_limits(q)
        return np.broadcast_to(-self.v_max, np.shape(q)), np.broadcast_to(self.v_max, np.shape(q))

    def speed_within(self, q_low: np.ndarray, q_high: np.ndarray, direction: np.ndarray | None = None) -> np.ndarray:
        """Per joint, the highest speed allowed anywhere between `q_low` and `q_high`: the bound a plan keeps
        over a path whose joints stay in that box. The envelope falls towards each limit, so its least is at
        the box's corners: moving up (`direction` > 0) the upper bound's at `q_high`, moving down the lower's
        at `q_low`, and the less of the two for a joint that may move either way (0, or no `direction`). So a
        joint at its limit may leave it, though it may not come at speed to it."""
        up = self.velocity_bounds(np.asarray(q_high, float))[1]
        down = -self.velocity_bounds(np.asarray(q_low, float))[0]
        both = np.minimum(up, down)
        if direction is None:
            return both
        return np.where(np.asarray(direction) > 0, up, np.where(np.asarray(direction) < 0, down, both))

    @property
    def middle(self) -> np.ndarray:
        return (self.q_min + self.q_max) / 2

    def within(self, q: np.ndarray, tolerance: float = 0.0) -> bool:
        return bool(np.all(q >= self.q_min - tolerance) and np.all(q <= self.q_max + tolerance))


PANDA_LIMITS = JointLimits("Panda", Q_MIN, Q_MAX, V_MAX, A_MAX, J_MAX)
FR3_LIMITS = JointLimits("FR3", FR3_Q_MIN, FR3_Q_MAX, FR3_V_MAX, FR3_A_MAX, FR3_J_MAX, position_dependent_velocity=True)
ROBOT_LIMITS: dict[Robot, JointLimits] = {"panda": PANDA_LIMITS, "fr3": FR3_LIMITS}
assert set(ROBOT_LIMITS) == set(get_args(Robot)), "every robot a cell may name has its limits"


@dataclass(frozen=True)
class PandaFiles:
    share: Path  # the package:// root
    description: Path

    @property
    def urdf(self) -> Path:
        return self.description / "urdf" / "panda.urdf"

    @property
    def srdf(self) -> Path:
        return self.description / "srdf" / "panda.srdf"

    @property
    def collision_meshes(self) -> Path:
        return self.description / "meshes" / "collision"


def _find_share() -> Path:
    import sysconfig

    for key in ("purelib", "platlib"):
        share = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share"
        if (share / "example-robot-data").is_dir():
            return share
    raise FileNotFoundError("example-robot-data is not installed (no cmeel.prefix/share/example-robot-data)")


@functools.cache
def panda_files() -> PandaFiles:
    share = _find_share()
    return PandaFiles(share=share, description=share / "example-robot-data" / "robots" / "panda_description")


@functools.cache
def robot_frames() -> frozenset[str]:
    """Names of the robot's frames (its URDF links and joints, as pinocchio names its frames), read
    without building a model: enough to check a camera mount frame."""
    import xml.etree.ElementTree as ElementTree

    root = ElementTree.parse(panda_files().urdf).getroot()
    return frozenset(e.attrib["name"] for e in root if e.tag in ("link", "joint"))


@dataclass(frozen=True)
class ArmModel:
    """Pinocchio model of the 7-joint arm (fingers locked), with its collision geometry and the limits
    of the robot it models."""

    model: pin.Model
    collision: pin.GeometryModel
    tool_frame_id: int
    hand_frame_id: int
    limits: JointLimits = PANDA_LIMITS


def load_arm_model(finger_width: float = GRIPPER_MAX_WIDTH, robot: Robot = "panda") -> ArmModel:
    """`robot`'s arm with both fingers locked at `finger_width`/2 each (the width between the pads)."""
    import pinocchio as pin

    files = panda_files()
    # collision geometry only: the visual meshes took 0.7 s to load, for nothing
    full, collision = pin.buildModelsFromUrdf(
        str(files.urdf), package_dirs=[str(files.share)], geometry_types=[pin.COLLISION]
    )
    q_lock = pin.neutral(full)
    finger_ids = [full.getJointId(name) for name in FINGER_JOINTS]
    for jid in finger_ids:
        q_lock[full.joints[jid].idx_q] = finger_width / 2
    model, collision = pin.buildReducedModel(full, collision, finger_ids, q_lock)
    collision.addAllCollisionPairs()
    pin.removeCollisionPairs(model, collision, str(files.srdf))
    limits = ROBOT_LIMITS[robot]
    model.lowerPositionLimit, model.upperPositionLimit = limits.q_min.copy(), limits.q_max.copy()
    return ArmModel(
        model=model,
        collision=collision,
        tool_frame_id=model.getFrameId(TOOL_FRAME),
        hand_frame_id=model.getFrameId(HAND_FRAME),
        limits=limits,
    )


def panda_mjspec() -> mujoco.MjSpec:
    """The Panda (arm + hand) as a MuJoCo spec, read from the same URDF pinocchio loads.

    MuJoCo cannot resolve `package://`, so a `<mujoco><compiler/></mujoco>` block points it at the
    collision STLs; visual `.dae` meshes are discarded. The finger `<mimic>` becomes an equality.
    Actuators, pads and everything else a simulation adds are left to the caller.
    """
    import re

    import mujoco

    files = panda_files()
    compiler = (
        f'<mujoco><compiler meshdir="{files.collision_meshes}" strippath="true" discardvisual="true"'
        ' balanceinertia="true" fusestatic="false"/></mujoco>'
    )
    urdf = re.sub(r"(<robot[^>]*>)", lambda m: m.group(1) + compiler, files.urdf.read_text(), count=1)
    return mujoco.MjSpec.from_string(urdf)
