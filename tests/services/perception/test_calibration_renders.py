"""Calibration on real renders: the ChArUco board the sim prints is found where truth says it is, and
the whole procedure (motion's views, captures, detection, every hand-eye solver, the refinement)
recovers seeded camera mount errors, checked against the simulator's truth."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from lab.calibration import calibrate, move
from schemas.arm import CaptureRequest
from schemas.settings import SimSettings
from schemas.sim import SimFault
from services.motion.primitives import Planner
from services.perception.board import camera_matrix, detect_board, object_points
from services.perception.calibration import observe_board
from services.perception.pipeline import frame_arrays
from services.sim_arm.simulator import Simulator
from sonrt.camera import CameraPose, mount_transform
from sonrt.transforms import from_pose, rotation_angle, transform_points

# The sim's camera as a real one is: depth noise and holes, color noise, lighting that varies per reset.
SETTINGS = SimSettings(noise_seed=5)


@pytest.fixture(scope="module")
def sim(cell):
    sim = Simulator(cell, SETTINGS)
    yield sim
    sim.close()


@pytest.fixture(scope="module")
def planner(cell):
    return Planner(cell)


def true_camera(sim: Simulator, q) -> pin.SE3:
    truth = sim.truth()
    return CameraPose(sim.cell.camera).base_from_mount(q) * from_pose(truth.camera_mount)


def test_the_board_is_found_where_truth_says_in_every_planned_view(sim, planner, cell):
    sim.reset(seed=1)
    board = cell.calibration_board
    board_truth = from_pose(sim.truth().calibration_board)
    planned = planner.calibration_views(
        8, mount_transform(cell.camera), cell.camera.mount_frame, np.array(sim.arm_state().q)
    )
    for view in planned:
        move(sim, planner, view.q)
        frame = sim.capture(CaptureRequest(depth=False))
        found = detect_board(frame_arrays(frame)[0], board, frame.intrinsics)
        assert found.usable and len(found.ids) == 24, found.problem
        expected = true_camera(sim, frame.q).inverse() * board_truth
        assert np.linalg.norm(found.camera_from_board.translation - expected.translation) < 5e-4
        assert np.degrees(rotation_angle(found.camera_from_board.rotation, expected.rotation)) < 0.1
        # corners where the true camera projects them: the rendered principal point is the configured one
        camera_from_corners = transform_points(expected, object_points(board, found.ids))
        projected = (camera_matrix(frame.intrinsics) @ camera_from_corners.T).T
        offset = found.corners - projected[:, :2] / projected[:, 2:]
        assert np.abs(offset.mean(axis=0)).max() < 0.05 and np.sqrt(np.mean(offset**2)) < 0.2, offset.mean(axis=0)


def test_a_frame_without_the_board_says_so(sim, planner, cell):
    sim.reset(seed=1)
    move(sim, planner, cell.poses.views[0])
    observation = observe_board(sim.capture(CaptureRequest(depth=False)), cell.calibration_board)
    assert observation.camera_from_board is None and observation.corner_ids == []
    assert "no ChArUco corner" in observation.problem


@pytest.mark.parametrize(
    "xyz, rpy",
    [((0.015, -0.01, 0.012), (0.035, -0.026, 0.017)), ((-0.02, 0.0, 0.0), (0.0, 0.052, 0.0))],
    ids=["2cm-and-2deg-about-three-axes", "2cm-and-3deg-pitch"],
)
def test_a_seeded_mount_error_is_recovered_to_a_fraction_of_a_millimetre(sim, planner, cell, xyz, rpy):
    """The views are aimed with cell.yaml's (wrong) mount, as a cell told nothing would aim them."""
    sim.reset(seed=3)
    sim.inject_fault(SimFault(camera_mount_offset_xyz=xyz, camera_mount_offset_rpy=rpy))
    try:
        run = calibrate(sim, planner, 15, go_home=False)
        mm, deg = run.error(sim)
    finally:
        sim.inject_fault(SimFault(camera_mount_offset_xyz=(0, 0, 0), camera_mount_offset_rpy=(0, 0, 0)))
    reply = run.reply
    assert reply.views_used >= 14 and reply.views_without_board == 0
    assert mm < 0.5 and deg < 0.05, (mm, deg)
    assert reply.consistency_mm < 0.5 and reply.reprojection_px < 0.3
    assert len(reply.methods) == 7 and reply.method.endswith("+refined")
