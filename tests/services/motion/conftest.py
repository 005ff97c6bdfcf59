"""What the motion tests share: the arm model, the cell config and the tool's pose."""

import pinocchio as pin
import pytest

from sonrt.config import load_cell_config
from sonrt.robot_model import load_arm_model


@pytest.fixture(scope="module")
def arm():
    return load_arm_model()


@pytest.fixture(scope="module")
def cell():
    return load_cell_config()


def tool_pose(arm, q) -> pin.SE3:
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    return data.oMf[arm.tool_frame_id].copy()
