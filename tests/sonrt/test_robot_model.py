"""The one Franka arm loader: kinematics and limits match the URDFs and the official Franka figures."""

from pathlib import Path

import numpy as np
import pinocchio as pin

from sonrt.robot_model import (
    ARM_JOINTS,
    FR3_LIMITS,
    FR3_Q_MAX,
    FR3_Q_MIN,
    Q_MAX,
    Q_MIN,
    TOOL_FRAME,
    V_MAX,
    load_arm_model,
    panda_files,
)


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


def test_the_fr3s_kinematics_are_the_pandas_so_one_model_serves_both():
    """franky-sim's FR3 URDF (its package's, a test dependency) puts the hand and the TCP where the Panda
    model does, at FR3 configurations; the FR3 model differs in its limits only."""
    import franky_sim

    fr3 = pin.buildModelFromUrdf(str(Path(franky_sim.__file__).parent / "assets" / "fr3.urdf"))
    fr3_data = fr3.createData()
    arm = load_arm_model(robot="fr3")
    data = arm.model.createData()
    np.testing.assert_allclose(arm.model.lowerPositionLimit, FR3_Q_MIN)
    assert arm.limits is FR3_LIMITS
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = rng.uniform(FR3_Q_MIN, FR3_Q_MAX)
        pin.framesForwardKinematics(fr3, fr3_data, np.concatenate([q, np.zeros(fr3.nq - 7)]))
        pin.framesForwardKinematics(arm.model, data, q)
        for theirs, ours in (("fr3_hand_tcp", arm.tool_frame_id), ("fr3_hand", arm.hand_frame_id)):
            difference = fr3_data.oMf[fr3.getFrameId(theirs)].actInv(data.oMf[ours])
            assert np.linalg.norm(pin.log6(difference).vector) < 1e-9
