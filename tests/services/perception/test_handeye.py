"""Hand-eye calibration on synthetic views of a known camera mount and board: every solver, the choice
by consistency, outlier views, the joint refinement, and too few views."""

from __future__ import annotations

import cv2
import numpy as np
import pinocchio as pin
import pytest

from services.perception.handeye import MIN_VIEWS, CalibrationError, View, board_predictions, solve_hand_eye, spread
from sonrt.transforms import pose, rotation_angle

K = np.array([[605.0, 0.0, 320.0], [0.0, 605.0, 240.0], [0.0, 0.0, 1.0]])
TRUE_MOUNT = pose((0.062, 0.011, 0.035), (0.03, -0.02, 1.6))  # camera in the mount frame
TRUE_BOARD = pose((0.23, 0.49, 0.003), (np.pi, 0.0, 0.0))  # board frame in the base
CORNERS = np.array([[x, y, 0.0] for y in np.arange(1, 5) * 0.035 for x in np.arange(1, 7) * 0.035])
CENTER = np.array([0.1225, 0.0875, 0.0])


def board_pose_from_pixels(pixels: np.ndarray) -> pin.SE3:
    ok, rvec, tvec = cv2.solvePnP(CORNERS, pixels, K, None, flags=cv2.SOLVEPNP_IPPE)
    assert ok
    rvec, tvec = cv2.solvePnPRefineLM(CORNERS, pixels, K, None, rvec, tvec)
    return pin.SE3(cv2.Rodrigues(rvec)[0], tvec.ravel())


def synthetic_views(count: int, rng: np.random.Generator, pixel_noise: float = 0.05) -> list[View]:
    """Cameras 0.4 m from the board's center, looking at it along tilted and rolled lines of sight; the
    mount frame where the true mount puts it; the corners projected with noise, the board's pose solved
    from those pixels as the detector does."""
    views = []
    center = TRUE_BOARD.act(CENTER)
    for _ in range(count):
        tilt = rng.uniform(-0.35, 0.35, 2)
        eye = center + 0.4 * (pin.exp3(np.array([tilt[0], tilt[1], 0.0])) @ np.array([0.0, 0.0, 1.0]))
        z = (center - eye) / np.linalg.norm(center - eye)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        roll = pin.SE3(pin.exp3(np.array([0.0, 0.0, rng.uniform(-0.5, 0.5)])), np.zeros(3))
        camera = pin.SE3(np.column_stack([x, np.cross(z, x), z]), eye) * roll
        camera_from_board = camera.inverse() * TRUE_BOARD
        points = CORNERS @ camera_from_board.rotation.T + camera_from_board.translation
        pixels = points[:, :2] / points[:, 2:] * 605.0 + [320.0, 240.0] + rng.normal(0, pixel_noise, (len(CORNERS), 2))
        views.append(View(camera * TRUE_MOUNT.inverse(), board_pose_from_pixels(pixels), CORNERS, pixels))
    return views


def errors(mount: pin.SE3) -> tuple[float, float]:
    return float(np.linalg.norm(mount.translation - TRUE_MOUNT.translation) * 1e3), float(
        np.degrees(rotation_angle(mount.rotation, TRUE_MOUNT.rotation))
    )


def test_every_solver_runs_those_that_solve_are_close_and_so_is_the_refined_result():
    views = synthetic_views(16, np.random.default_rng(3))
    result = solve_hand_eye(views, K, CENTER)
    names = {m.name for m in result.methods}
    assert names == {"tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li"}
    solved = [m for m in result.methods if m.mount_from_camera is not None]
    assert len(solved) >= 5, [m.error for m in result.methods]  # a solver that fails says why, and the others go on
    assert all(m.error for m in result.methods if m.mount_from_camera is None)
    for method in solved:
        mm, deg = errors(method.mount_from_camera)
        assert mm < 3.0 and deg < 0.2, (method.name, mm, deg)
    mm, deg = errors(result.mount_from_camera)
    assert result.method.endswith("+refined")
    assert mm < 0.3 and deg < 0.06, (mm, deg)  # 0.05 px of noise on 16 views
    assert mm <= max(errors(m.mount_from_camera)[0] for m in solved)
    assert np.linalg.norm(result.base_from_board.translation - TRUE_BOARD.translation) < 3e-4
    assert result.reprojection_px < 0.1 and result.views_rejected == ()


def test_the_method_chosen_is_the_one_whose_board_predictions_agree_best():
    views = synthetic_views(12, np.random.default_rng(4))
    result = solve_hand_eye(views, K, CENTER, refine_jointly=False)
    solved = [m for m in result.methods if m.mount_from_camera is not None]
    assert result.method == min(solved, key=lambda m: m.spread.score()).name


def test_a_view_whose_joint_state_is_off_is_rejected_as_an_outlier():
    views = synthetic_views(14, np.random.default_rng(5))
    bad = views[6]
    views[6] = View(
        bad.base_from_mount * pose((0.0, 0.012, 0.0), (0.0, 0.02, 0.0)),
        bad.camera_from_board,
        bad.object_points,
        bad.image_points,
    )
    result = solve_hand_eye(views, K, CENTER)
    assert result.views_rejected == (6,)
    mm, deg = errors(result.mount_from_camera)
    assert mm < 0.5 and deg < 0.05


def test_a_wrong_mount_makes_the_board_predictions_spread():
    views = synthetic_views(10, np.random.default_rng(6))
    good = spread(board_predictions(views, TRUE_MOUNT), CENTER)
    wrong = spread(board_predictions(views, TRUE_MOUNT * pose((0.01, 0.0, 0.0), (0.0, 0.0, 0.02))), CENTER)
    assert good.rms_mm < 0.3 and wrong.rms_mm > 5 * good.rms_mm and wrong.rms_deg > good.rms_deg


def test_too_few_views_is_an_error_that_says_how_many():
    views = synthetic_views(MIN_VIEWS - 1, np.random.default_rng(7))
    with pytest.raises(CalibrationError, match=f"{MIN_VIEWS - 1} views .* at least {MIN_VIEWS}"):
        solve_hand_eye(views, K, CENTER)
