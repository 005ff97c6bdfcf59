"""Whether the model an arm serves (`arm_model`) is the robot its cell's config names.

A real arm serves the URDF its robot gave at connect; sim_arm the one it simulates. Motion plans, and the
recorder draws, with the packaged model (sonrt.robot_model) and the config robot's limits, so a served
model is taken only when it moves the flange as the packaged one does (link0 to link8, at sampled joint
angles) and its joint ranges hold the config robot's. Anything else is refused, with the reason: a cell
whose config says `fr3` on a Panda (or the other way round) must not be planned for.
"""

from __future__ import annotations

import functools
import logging
import threading
from typing import TYPE_CHECKING
from xml.etree import ElementTree

import numpy as np

from schemas import endpoints
from schemas.arm import ArmModel, ArmModelQuery
from schemas.config import Robot
from sonrt.bus import RequestFailed
from sonrt.robot_model import ARM_JOINTS, ROBOT_LIMITS, panda_files

if TYPE_CHECKING:
    import pinocchio as pin

log = logging.getLogger("sonrt.robot_description")

FLANGE_TOLERANCE = 1e-6  # m and rad: URDFs round their origins to about 1e-7
RANGE_TOLERANCE = 1e-4  # rad: the ranges are given to 4 decimals
SAMPLES = 20  # joint angles the flange is compared at, drawn within the config robot's ranges


class ArmModelRefused(Exception):
    """The arm's model is not the config's robot (`unavailable`: the arm served none)."""

    def __init__(self, message: str, unavailable: bool = False):
        super().__init__(message)
        self.unavailable = unavailable


def _arm_chain(model: pin.Model) -> tuple[list[int], int, int]:
    """The configuration indices of joints 1 to 7 and the frames of link0 and link8, by their names' ends
    (libfranka's URDFs name them `joint1`/`link8`, Franka's descriptions `fr3_joint1`, ours `panda_joint1`)."""

    def one(names: list[str], suffix: str, keep=lambda k: True) -> int:
        found = [k for k, name in enumerate(names) if (name == suffix or name.endswith("_" + suffix)) and keep(k)]
        if len(found) != 1:
            raise ValueError(f"{len(found)} joints or links named *{suffix}, not one")
        return found[0]

    def revolute(k: int) -> bool:  # not a finger's (prismatic) `panda_finger_joint1`
        return bool(model.joints[k].shortname().startswith("JointModelR"))

    joints = [one(list(model.names), f"joint{i}", revolute) for i in range(1, 8)]
    frames = [frame.name for frame in model.frames]
    return [model.joints[j].idx_q for j in joints], one(frames, "link0"), one(frames, "link8")


@functools.cache
def _packaged() -> pin.Model:
    import pinocchio as pin

    return pin.buildModelFromUrdf(str(panda_files().urdf))


def _flange_poses(model: pin.Model, samples: np.ndarray) -> list[pin.SE3]:
    import pinocchio as pin

    arm_q, link0, link8 = _arm_chain(model)
    data, poses = model.createData(), []
    for q in samples:
        full = pin.neutral(model)
        full[arm_q] = q
        pin.framesForwardKinematics(model, data, full)
        poses.append(data.oMf[link0].actInv(data.oMf[link8]))
    return poses


def model_mismatch(urdf: str, robot: Robot) -> str | None:
    """Why `urdf` is not `robot`'s arm (None when it is)."""
    import pinocchio as pin

    limits = ROBOT_LIMITS[robot]
    try:
        served = pin.buildModelFromXML(urdf)
        arm_q, _, _ = _arm_chain(served)
    except (RuntimeError, ValueError) as exc:
        return f"not a 7-joint Franka arm's URDF ({exc})"
    low, high = served.lowerPositionLimit[arm_q], served.upperPositionLimit[arm_q]
    for j in range(7):
        if limits.q_min[j] < low[j] - RANGE_TOLERANCE or limits.q_max[j] > high[j] + RANGE_TOLERANCE:
            return (
                f"its joint {j + 1} turns from {low[j]:.4f} to {high[j]:.4f} rad, the {limits.name}'s from "
                f"{limits.q_min[j]:.4f} to {limits.q_max[j]:.4f}"
            )
    samples = np.random.default_rng(0).uniform(limits.q_min, limits.q_max, (SAMPLES, 7))
    apart = max(
        float(np.linalg.norm(pin.log(theirs.actInv(ours)).vector))
        for theirs, ours in zip(_flange_poses(served, samples), _flange_poses(_packaged(), samples))
    )
    if apart > FLANGE_TOLERANCE:
        return f"its flange is {apart:.2e} m/rad from the {limits.name}'s at the same joint angles: other kinematics"
    return None


def simulated_model(robot: Robot) -> str:
    """The URDF sim_arm simulates for a cell of `robot`: the packaged Panda's, with that robot's joint ranges
    (as services/sim_arm/scene.py gives them to MuJoCo)."""
    limits = ROBOT_LIMITS[robot]
    root = ElementTree.parse(panda_files().urdf).getroot()
    for joint in root.iter("joint"):
        if joint.get("name") in ARM_JOINTS:
            j = ARM_JOINTS.index(str(joint.get("name")))
            limit = joint.find("limit")
            assert limit is not None, f"{joint.get('name')} has a <limit>"
            limit.set("lower", f"{limits.q_min[j]:.4f}")
            limit.set("upper", f"{limits.q_max[j]:.4f}")
    return ElementTree.tostring(root, encoding="unicode")


class ArmModelCheck:
    """One cell's arm model, asked of its arm and checked against the config's robot. A model that passed is
    not asked again; a refusal or no answer is asked again at the next `verify`."""

    def __init__(self, node, cell: str, robot: Robot):
        self._node, self._cell, self._robot = node, cell, robot
        self._lock = threading.Lock()
        self._passed = False

    def verify(self) -> None:
        """Returns once the arm's model is the config's robot; else raises ArmModelRefused."""
        with self._lock:
            if self._passed:
                return
            try:
                served: ArmModel = self._node.ask(endpoints.arm_model, ArmModelQuery(), cell=self._cell)
            except RequestFailed as exc:
                raise ArmModelRefused(f"the arm of cell {self._cell} serves no model: {exc}", unavailable=True) from exc
            problem = model_mismatch(served.urdf, self._robot)
            if problem is not None:
                message = (
                    f"the {served.source} model the arm of cell {self._cell} serves is not the config's robot "
                    f"({self._robot}): {problem}"
                )
                log.error("%s", message)
                raise ArmModelRefused(message)
            log.info("cell %s: the arm's %s model is the config's robot (%s)", self._cell, served.source, self._robot)
            self._passed = True
