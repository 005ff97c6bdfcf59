"""The motion blur predicted for a frame taken on the move: a bound on how far any point of the scene
moves across the image during the exposure, checked against points projected before and after."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from schemas.arm import CameraFrame, CameraIntrinsics
from schemas.perception import ArmMatch
from services.perception.blur import frame_blur_px, nearest_depth, predicted_blur_px
from sonrt.camera import CameraPose
from sonrt.config import load_cell_config

K = CameraIntrinsics(width=640, height=480, fx=605.0, fy=605.0, cx=320.0, cy=240.0)
EXPOSURE_S = 0.01


def projected_travel_px(linear, angular, depth: float) -> float:
    """The largest image travel over a grid of scene points at `depth` and beyond, for the camera moving
    with (linear, angular) for the exposure: the truth the bound must hold."""
    us, vs = np.meshgrid(np.linspace(0, K.width, 9), np.linspace(0, K.height, 7))
    travel = 0.0
    for z in (depth, 2 * depth):
        points = np.stack([(us.ravel() - K.cx) * z / K.fx, (vs.ravel() - K.cy) * z / K.fy, np.full(us.size, z)])
        moved = pin.exp6(pin.Motion(np.asarray(linear, float), np.asarray(angular, float)) * EXPOSURE_S)
        seen = moved.rotation.T @ (points - moved.translation[:, None])  # the points in the moved camera
        u, v = K.fx * seen[0] / seen[2] + K.cx, K.fy * seen[1] / seen[2] + K.cy
        travel = max(travel, float(np.max(np.hypot(u - us.ravel(), v - vs.ravel()))))
    return travel


def test_a_camera_at_rest_blurs_nothing():
    assert predicted_blur_px(np.zeros(3), np.zeros(3), 0.5, K, EXPOSURE_S) == 0.0


def test_a_sideways_motion_blurs_by_focal_length_times_speed_over_depth_times_exposure():
    assert predicted_blur_px(np.array([0.1, 0, 0]), np.zeros(3), 0.5, K, EXPOSURE_S) == pytest.approx(605 * 0.2 * 0.01)


@pytest.mark.parametrize(
    "linear, angular",
    [
        ([0.1, 0.0, 0.0], [0.0, 0.0, 0.0]),
        ([0.0, 0.05, 0.0], [0.0, 0.0, 0.0]),
        ([0.0, 0.0, 0.2], [0.0, 0.0, 0.0]),
        ([0.0, 0.0, 0.0], [0.1, 0.0, 0.0]),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.3]),
        ([0.05, -0.03, 0.1], [0.05, -0.08, 0.1]),
    ],
)
def test_the_bound_holds_every_projected_point_and_is_not_loose_by_more_than_it_must_be(linear, angular):
    bound = predicted_blur_px(np.array(linear), np.array(angular), 0.4, K, EXPOSURE_S)
    travel = projected_travel_px(linear, angular, 0.4)
    assert travel <= bound * 1.01  # the small-motion bound, to first order
    assert bound <= 2.5 * travel  # each term is reached at some corner; summed they overstate at most this


def test_the_nearest_surface_is_a_low_percentile_of_the_valid_depth_or_the_fallback():
    depth = np.full((40, 40), 0.6, np.float32)
    depth[0, :12] = 0.0  # holes
    depth[8, 8] = 0.01  # one noisy pixel (on the sampled grid) is not the nearest surface
    assert nearest_depth(depth, 0.2) == pytest.approx(0.6)
    depth[20:, :] = 0.4  # a nearer surface over half the image is
    assert nearest_depth(depth, 0.2) == pytest.approx(0.4)
    assert nearest_depth(np.zeros((4, 4), np.float32), 0.2) == 0.2
    assert nearest_depth(None, 0.2) == 0.2


def test_a_frame_taken_while_the_wrist_turns_is_blurred_and_one_at_rest_is_not():
    cell = load_cell_config()
    camera_pose = CameraPose(cell.camera)
    view = list(cell.poses.views[0])
    frame = CameraFrame(
        intrinsics=K,
        rgb=bytes(3 * K.width * K.height),
        depth=np.full((K.height, K.width), 0.55, np.float32).tobytes(),
        q=view,
        sim_time=0.0,
        frame_period_s=1 / 30,
        exposure_s=EXPOSURE_S,
    )
    turning = ArmMatch(q=view, gap_s=0.01, moved_rad=0.005, dq=[0.0] * 6 + [0.5])  # the flange joint at 0.5 rad/s
    slower = turning.model_copy(update={"dq": [0.0] * 6 + [0.1]})
    still = turning.model_copy(update={"dq": [0.0] * 7})
    blurred = frame_blur_px(frame, turning, camera_pose, cell.camera.depth_min)
    assert blurred is not None and blurred > 1.0
    assert frame_blur_px(frame, slower, camera_pose, cell.camera.depth_min) == pytest.approx(blurred / 5)
    assert frame_blur_px(frame, still, camera_pose, cell.camera.depth_min) == pytest.approx(0.0, abs=1e-9)
    assert frame_blur_px(frame, turning.model_copy(update={"dq": None}), camera_pose, 0.2) is None  # unknown
    assert frame_blur_px(frame, None, camera_pose, 0.2) is None
