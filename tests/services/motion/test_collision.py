import numpy as np
import pytest

from services.motion.collision import CHECK_SPACING, CollisionScene, book_boxes, shelf_boxes
from services.motion.grasps import BookBox, pick_poses, slot_center
from services.motion.ik import solve_ik
from services.motion.trajectory import Limits, joint_motion
from sonrt.robot_model import load_arm_model


@pytest.fixture(scope="module")
def book(cell):
    return BookBox.of(cell.books[0])


def test_home_is_free_although_the_base_stands_on_the_floor(arm, cell):
    scene = CollisionScene(arm, shelf_boxes(cell.shelf))
    assert not scene.in_collision(np.array(cell.poses.home))


def test_hand_pushed_into_a_book_collides_with_it(arm, cell, book):
    center = slot_center(cell.shelf, 1, book)
    grasp = pick_poses(cell.shelf, center, book, "fingers_up").grasp
    inside = grasp.copy()
    inside.translation[0] += 0.08  # the hand's body (about 6 cm behind the fingertips) pushed into the book
    q = solve_ik(arm, inside, np.array(cell.poses.home)).q
    scene = CollisionScene(arm, shelf_boxes(cell.shelf) + book_boxes({"b1": (center, book)}))
    pairs = scene.colliding_pairs(q)
    assert any("b1" in pair for pair in pairs)


def test_open_hand_around_the_book_at_the_grasp_is_free(arm, cell, book):
    center = slot_center(cell.shelf, 1, book)
    grasp = pick_poses(cell.shelf, center, book, "fingers_up").grasp
    q = solve_ik(arm, grasp, np.array(cell.poses.home)).q
    scene = CollisionScene(arm, shelf_boxes(cell.shelf) + book_boxes({"b1": (center, book)}))
    assert scene.colliding_pairs(q) == []


def test_held_book_is_checked_against_the_shelf(cell, book):
    closed = load_arm_model(book.thickness)
    center = slot_center(cell.shelf, 4, book)
    grasp = pick_poses(cell.shelf, center, book, "fingers_up").grasp
    sunk = grasp.copy()
    sunk.translation[2] -= 0.03  # the held book 3 cm into its board
    q = solve_ik(closed, sunk, np.array(cell.poses.home)).q
    empty_hand = CollisionScene(closed, shelf_boxes(cell.shelf))
    holding = CollisionScene(closed, shelf_boxes(cell.shelf), held_book=book)
    assert not empty_hand.in_collision(q)
    assert ("held_book", "board1") in holding.colliding_pairs(q) or ("board1", "held_book") in holding.colliding_pairs(
        q
    )


def test_path_check_spacing_at_the_hand_is_at_most_one_centimeter(arm, cell):
    scene = CollisionScene(arm, shelf_boxes(cell.shelf))
    home = np.array(cell.poses.home)
    far = np.array([1.2, 0.3, -0.5, -1.2, 0.8, 2.5, -1.0])
    # Only the two end configurations: the check must fill in the joint-space line between them.
    result = scene.check_path(np.array([home, far]))
    assert result.max_spacing <= CHECK_SPACING
    assert result.checked > 50
    sampled = joint_motion([home, far], Limits.official(1.0))
    assert scene.check_path(sampled.q).max_spacing <= CHECK_SPACING


def test_path_through_the_shelf_is_rejected_where_it_collides(arm, cell, book):
    grasp = pick_poses(cell.shelf, slot_center(cell.shelf, 1, book), book, "fingers_up").grasp
    inside_board = grasp.copy()
    inside_board.translation[2] = cell.shelf.row_board_z[1] - cell.shelf.board_thickness / 2
    q_board = solve_ik(arm, inside_board, np.array(cell.poses.home)).q
    scene = CollisionScene(arm, shelf_boxes(cell.shelf))
    result = scene.check_path(np.array([np.array(cell.poses.home), q_board]))
    assert not result.ok
    assert 0 < result.collision_at <= 1
    assert result.pairs
