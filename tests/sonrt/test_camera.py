"""Where the camera is: forward kinematics of the mount frame times the hand-eye extrinsic."""

import numpy as np
import pinocchio as pin
import pytest

from schemas.config import CameraConfig
from sonrt.camera import CameraPose, mount_transform
from sonrt.config import load_cell_config
from sonrt.robot_model import load_arm_model


@pytest.fixture(scope="module")
def arm():
    return load_arm_model()


@pytest.fixture(scope="module")
def cell():
    return load_cell_config()


def test_camera_pose_is_mount_frame_fk_times_the_hand_eye(arm, cell):
    q = np.array(cell.poses.home)
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    expected = data.oMf[arm.hand_frame_id] * mount_transform(cell.camera)
    got = CameraPose(cell.camera, arm).base_from_camera(q)
    assert got.isApprox(expected, 1e-12)


def test_hand_eye_is_the_configured_translation_and_rotation(cell):
    mount = mount_transform(cell.camera)
    assert mount.translation == pytest.approx(cell.camera.mount.xyz)
    # yaw pi/2: the optical x axis is the hand's y axis, the optical axis is the hand's z (approach) axis
    assert mount.rotation[:, 0] == pytest.approx([0, 1, 0], abs=1e-12)
    assert mount.rotation[:, 2] == pytest.approx([0, 0, 1], abs=1e-12)


def test_an_unknown_mount_frame_is_a_clear_error(arm, cell):
    camera = CameraConfig.model_validate({**cell.camera.model_dump(), "mount_frame": "panda_nose"})
    with pytest.raises(ValueError, match="panda_nose"):
        CameraPose(camera, arm)


def test_a_joint_state_of_the_wrong_size_is_a_clear_error(arm, cell):
    with pytest.raises(ValueError, match="7 joint values"):
        CameraPose(cell.camera, arm).base_from_camera([0.0] * 6)
