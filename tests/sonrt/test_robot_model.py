"""The one Panda loader: kinematics and limits match the URDF and the official Franka figures."""

import numpy as np
import pinocchio as pin

from sonrt.robot_model import ARM_JOINTS, Q_MAX, Q_MIN, TOOL_FRAME, V_MAX, load_arm_model, panda_files


def test_urdf_and_meshes_are_found():
    files = panda_files()
    assert files.urdf.is_file() and files.srdf.is_file()
    assert (files.collision_meshes / "hand.stl").is_file()


def test_arm_model_has_seven_joints_with_official_limits():
    arm = load_arm_model()
    model = arm.model
    assert model.nq == 7 and [model.names[i] for i in range(1, 8)] == list(ARM_JOINTS)
    np.testing.assert_allclose(model.lowerPositionLimit, Q_MIN)
    np.testing.assert_allclose(model.upperPositionLimit, Q_MAX)
    np.testing.assert_allclose(model.velocityLimit, V_MAX)


def test_tool_frame_sits_between_the_fingertips():
    arm = load_arm_model()
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, np.zeros(7))
    hand, tool = data.oMf[arm.hand_frame_id], data.oMf[arm.tool_frame_id]
    offset = hand.actInv(tool.translation)
    np.testing.assert_allclose(offset, [0, 0, 0.1034], atol=1e-9)
    assert arm.model.frames[arm.tool_frame_id].name == TOOL_FRAME


def test_self_collision_pairs_are_filtered_by_the_srdf():
    arm = load_arm_model()
    n = len(arm.collision.geometryObjects)
    assert 0 < len(arm.collision.collisionPairs) < n * (n - 1) // 2
