"""The one place that loads the Franka Panda model (example-robot-data's URDF).

Pinocchio (motion, perception) and MuJoCo (sim_arm) both start from `PANDA.urdf`, so the
simulator and the planner share kinematics by construction.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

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
    """Pinocchio model of the 7-joint arm (fingers locked), with its collision geometry."""

    model: pin.Model
    collision: pin.GeometryModel
    tool_frame_id: int
    hand_frame_id: int


def load_arm_model(finger_width: float = GRIPPER_MAX_WIDTH) -> ArmModel:
    """The arm with both fingers locked at `finger_width`/2 each (the width between the pads)."""
    import pinocchio as pin

    files = panda_files()
    full, collision, _visual = pin.buildModelsFromUrdf(
        str(files.urdf), package_dirs=[str(files.share)], geometry_types=[pin.COLLISION, pin.VISUAL]
    )
    q_lock = pin.neutral(full)
    finger_ids = [full.getJointId(name) for name in FINGER_JOINTS]
    for jid in finger_ids:
        q_lock[full.joints[jid].idx_q] = finger_width / 2
    model, collision = pin.buildReducedModel(full, collision, finger_ids, q_lock)
    collision.addAllCollisionPairs()
    pin.removeCollisionPairs(model, collision, str(files.srdf))
    return ArmModel(
        model=model,
        collision=collision,
        tool_frame_id=model.getFrameId(TOOL_FRAME),
        hand_frame_id=model.getFrameId(HAND_FRAME),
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
