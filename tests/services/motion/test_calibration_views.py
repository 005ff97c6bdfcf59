"""The calibration view set: enough collision-free views, each showing the whole board, spanning the
rotations hand-eye calibration needs, ordered for travel, and a clear error when they cannot be had."""

from __future__ import annotations

import numpy as np
import pytest

from services.motion.calibration_views import (
    LIMIT_MARGIN_RAD,
    MIN_SPAN_DEG,
    ViewPlanningError,
    board_in_image,
    camera_candidates,
    rotation_spans_deg,
)
from services.motion.collision import CollisionScene, fixture_boxes
from services.motion.primitives import Planner
from sonrt.camera import CameraPose, mount_transform
from sonrt.robot_model import Q_MAX, Q_MIN


@pytest.fixture(scope="module")
def planner(cell):
    return Planner(cell)


@pytest.fixture(scope="module")
def planned(planner, cell):
    return planner.calibration_views(
        18, mount_transform(cell.camera), cell.camera.mount_frame, np.array(cell.poses.home)
    )


def test_eighteen_views_each_collision_free_inside_the_limits_with_the_whole_board_in_the_image(planned, cell, arm):
    scene = CollisionScene(arm, fixture_boxes(cell))
    camera = CameraPose(cell.camera)
    assert len(planned) == 18
    for view in planned:
        assert not scene.in_collision(view.q), view.label
        assert np.all(view.q > Q_MIN + LIMIT_MARGIN_RAD - 1e-9) and np.all(view.q < Q_MAX - LIMIT_MARGIN_RAD + 1e-9)
        at_q = camera.base_from_camera(view.q)  # the IK put the camera where the view wanted it
        assert np.linalg.norm(at_q.translation - view.base_from_camera.translation) < 1e-3
        assert board_in_image(cell, at_q, cell.camera.intrinsics)


def test_the_views_span_more_than_thirty_degrees_about_two_axes(planned):
    spans = sorted(rotation_spans_deg([v.base_from_camera for v in planned]), reverse=True)
    assert spans[1] >= MIN_SPAN_DEG, spans


def test_the_views_are_ordered_nearest_first_from_the_start(planner, cell, planned):
    start = np.array(cell.poses.home)
    first = planned[0]
    assert all(np.max(np.abs(first.q - start)) <= np.max(np.abs(v.q - start)) + 1e-9 for v in planned)


def test_the_candidate_grid_has_every_tilt_in_each_round(cell):
    candidates = camera_candidates(cell)
    assert len(candidates) == 54 and len({label for label, _ in candidates}) == 54
    first_round = [label.split(",")[0] for label, _ in candidates[:9]]
    assert len(set(first_round)) == 9


def test_more_views_than_the_grid_can_give_is_an_error_that_says_why(planner, cell):
    with pytest.raises(ViewPlanningError, match=r"only \d+ of 60 calibration views are feasible"):
        planner.calibration_views(60, mount_transform(cell.camera), cell.camera.mount_frame, np.array(cell.poses.home))


def test_a_cell_without_a_board_cannot_plan_views(cell):
    bare = Planner(cell.model_copy(update={"calibration_board": None}))
    with pytest.raises(ViewPlanningError, match="no calibration_board"):
        bare.calibration_views(15, mount_transform(cell.camera), cell.camera.mount_frame, np.array(cell.poses.home))


def test_the_views_are_planned_for_the_cameras_own_intrinsics(planner, cell):
    """camera/info's (a real camera's factory calibration), not the config's: a narrower camera sees the
    whole board from fewer of the candidate poses."""
    config = cell.camera.intrinsics
    narrow = config.model_copy(update={"fx": 3 * config.fx, "fy": 3 * config.fy})
    with pytest.raises(ViewPlanningError, match=r"board not in the image"):
        planner.calibration_views(
            18, mount_transform(cell.camera), cell.camera.mount_frame, np.array(cell.poses.home), narrow
        )
