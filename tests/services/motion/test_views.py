"""One view pose per shelf row: the cell config's when it lists them, else derived from the shelf; on a
three-row shelf the derived ones look at their rows, and every slot of every row can be picked and placed."""

from __future__ import annotations

import numpy as np
import pytest

from services.motion.collision import CollisionScene, fixture_boxes
from services.motion.grasps import BookBox, slot_center
from services.motion.primitives import Planner
from services.motion.views import view_camera
from sonrt.camera import CameraPose
from sonrt.config import load_cell_config
from tests.services.motion.test_primitives import assert_executable

THREE_ROWS = load_cell_config("tests/data/three_rows.yaml")


@pytest.fixture(scope="module")
def three_rows():
    return Planner(THREE_ROWS)


def test_listed_view_poses_are_used_as_they_are(cell):
    assert [q.tolist() for q in Planner(cell).view_poses] == [list(q) for q in cell.poses.views]


def test_a_three_row_shelf_gets_a_view_per_row_that_sees_that_rows_slots(three_rows, arm):
    camera, scene = CameraPose(THREE_ROWS.camera), CollisionScene(arm, fixture_boxes(THREE_ROWS))
    shelf, k = THREE_ROWS.shelf, THREE_ROWS.camera
    assert len(three_rows.view_poses) == 3
    for row, q in enumerate(three_rows.view_poses):
        assert not scene.in_collision(q)
        at_q = camera.base_from_camera(q)
        assert np.linalg.norm(at_q.translation - view_camera(THREE_ROWS, row).translation) < 1e-3
        for slot in range(row * shelf.slots_per_row, (row + 1) * shelf.slots_per_row):
            p = at_q.actInv(np.array(THREE_ROWS.book_center(slot)))
            u, v = k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy
            assert 0 < u < k.width and 0 < v < k.height, (row, slot, u, v)


@pytest.mark.parametrize("slot", range(9))
def test_every_slot_of_a_three_row_shelf_can_be_picked_and_placed(three_rows, slot):
    book = BookBox(*THREE_ROWS.book_size())
    home = np.array(THREE_ROWS.poses.home)
    pick = three_rows.pick(home, slot_center(THREE_ROWS.shelf, slot, book), book, {})
    assert_executable(pick, home)
    place = three_rows.place(pick.end, slot, book, {})
    assert_executable(place, pick.end)


def test_a_view_for_a_row_the_shelf_does_not_have_is_refused(three_rows):
    with pytest.raises(ValueError, match="row 3 outside 0..2"):
        three_rows.view(np.array(THREE_ROWS.poses.home), 3, {})
