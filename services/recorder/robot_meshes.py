"""The Panda as the recorder draws it: every collision geometry of the URDF and where it is for a joint state.

The full URDF model (9 joints, fingers free) is used rather than the planner's reduced one, so the
fingers open and close with the measured gripper width. Links are the collision STLs (the viewer
does not read the visual `.dae` files); the fingers are the URDF's collision boxes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from sonrt.robot_model import ARM_JOINTS, FINGER_JOINTS, TOOL_FRAME, panda_files


@dataclass(frozen=True)
class LinkGeometry:
    """One collision geometry: a mesh file, or a box given by its half sizes."""

    name: str
    mesh: Path | None
    half_size: tuple[float, float, float] | None


class RobotMeshes:
    def __init__(self) -> None:
        files = panda_files()
        # collision geometry only (what the viewer draws): the visual meshes took 0.7 s to load, for nothing
        self.model, self.collision = pin.buildModelsFromUrdf(
            str(files.urdf), package_dirs=[str(files.share)], geometry_types=[pin.COLLISION]
        )
        self._data = self.model.createData()
        self._geometry_data = pin.GeometryData(self.collision)
        self._arm_q = [self.model.joints[self.model.getJointId(n)].idx_q for n in ARM_JOINTS]
        self._finger_q = [self.model.joints[self.model.getJointId(n)].idx_q for n in FINGER_JOINTS]
        self._tool_frame = self.model.getFrameId(TOOL_FRAME)
        self.links = [self._describe(g) for g in self.collision.geometryObjects]

    @staticmethod
    def _describe(geometry: pin.GeometryObject) -> LinkGeometry:
        shape = geometry.geometry
        if hasattr(shape, "halfSide"):
            return LinkGeometry(geometry.name, None, tuple(float(v) for v in shape.halfSide))
        mesh = Path(geometry.meshPath)
        if not mesh.is_file():
            raise FileNotFoundError(f"collision mesh of {geometry.name} not found: {mesh}")
        return LinkGeometry(geometry.name, mesh, None)

    def _configuration(self, q: list[float] | np.ndarray, gripper_width: float) -> np.ndarray:
        q = np.asarray(q, float)
        if q.shape != (len(ARM_JOINTS),):
            raise ValueError(f"expected {len(ARM_JOINTS)} joint values, got shape {q.shape}")
        full = pin.neutral(self.model)
        full[self._arm_q] = q
        full[self._finger_q] = np.clip(gripper_width, 0.0, 0.08) / 2  # each finger moves half the width
        return full

    def pose(self, q: list[float] | np.ndarray, gripper_width: float) -> tuple[list[tuple[str, pin.SE3]], np.ndarray]:
        """(name, pose in the robot base frame) of every geometry in `links`, and the tool position."""
        pin.forwardKinematics(self.model, self._data, self._configuration(q, gripper_width))
        pin.updateGeometryPlacements(self.model, self._data, self.collision, self._geometry_data)
        links = [(link.name, pin.SE3(pose)) for link, pose in zip(self.links, self._geometry_data.oMg)]
        tool = pin.updateFramePlacement(self.model, self._data, self._tool_frame).translation.copy()
        return links, tool

    def link_poses(self, q: list[float] | np.ndarray, gripper_width: float) -> list[tuple[str, pin.SE3]]:
        return self.pose(q, gripper_width)[0]

    def tool_position(self, q: list[float] | np.ndarray) -> np.ndarray:
        """The point between the fingertips (`panda_hand_tcp`) in the base frame."""
        pin.forwardKinematics(self.model, self._data, self._configuration(q, 0.0))
        return pin.updateFramePlacement(self.model, self._data, self._tool_frame).translation.copy()
