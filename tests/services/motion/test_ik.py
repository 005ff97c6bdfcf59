import numpy as np
import pinocchio as pin
import pytest

from services.motion.grasps import TOOL_ROTATIONS, BookBox, pick_poses, place_poses, slot_center
from services.motion.ik import solve_ik
from sonrt.robot_model import Q_MAX, Q_MIN
from tests.services.motion.conftest import tool_pose

POS_TOL = 1e-4
ROT_TOL = 1e-3


def assert_solves(arm, result, target):
    assert np.all(result.q >= Q_MIN) and np.all(result.q <= Q_MAX)
    reached = tool_pose(arm, result.q)
    assert np.linalg.norm(reached.translation - target.translation) <= POS_TOL
    assert np.linalg.norm(pin.log3(reached.rotation.T @ target.rotation)) <= ROT_TOL


def test_random_reachable_poses(arm):
    rng = np.random.default_rng(42)
    solved = 0
    for i in range(1000):
        target = tool_pose(arm, rng.uniform(Q_MIN, Q_MAX))
        result = solve_ik(arm, target, rng=np.random.default_rng(i))
        if result.success:
            assert_solves(arm, result, target)
            assert result.pos_err <= POS_TOL and result.rot_err <= ROT_TOL
            solved += 1
    assert solved >= 995


def test_seed_near_solution_gives_nearby_posture(arm):
    q_goal = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])
    target = tool_pose(arm, q_goal)
    result = solve_ik(arm, target, q_goal + 0.05)
    assert result.success
    assert np.linalg.norm(result.q - q_goal) < 1e-2


def test_unreachable_pose_is_a_clear_failure(arm):
    target = pin.SE3(np.eye(3), np.array([2.0, 0.0, 0.5]))  # 2 m away; the Panda reaches about 0.85 m
    result = solve_ik(arm, target, max_restarts=3)
    assert not result.success
    assert result.pos_err > 0.5
    assert np.all(result.q >= Q_MIN) and np.all(result.q <= Q_MAX)


def test_deterministic_for_a_seeded_rng(arm):
    target = tool_pose(arm, np.array([-1.5, 1.2, -2.0, -0.8, 2.0, 0.5, -2.0]))
    first = solve_ik(arm, target, np.zeros(7), rng=np.random.default_rng(7))
    second = solve_ik(arm, target, np.zeros(7), rng=np.random.default_rng(7))
    assert first.success == second.success
    np.testing.assert_array_equal(first.q, second.q)


@pytest.mark.parametrize("rotation", sorted(TOOL_ROTATIONS))
def test_every_grasp_and_place_pose_of_the_shelf(arm, cell, rotation):
    home = np.array(cell.poses.home)
    for book_config in cell.books:
        book = BookBox.of(book_config)
        for slot in range(cell.shelf.num_slots):
            grasp = pick_poses(cell.shelf, slot_center(cell.shelf, slot, book), book, rotation).grasp
            place = place_poses(cell.shelf, slot, book, rotation).place
            for target in (grasp, place):
                result = solve_ik(arm, target, home)
                assert result.success, f"slot {slot} {rotation}: {result}"
                assert_solves(arm, result, target)
