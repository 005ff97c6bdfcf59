import numpy as np
import pinocchio as pin
import pytest

from services.motion.grasps import TOOL_ROTATIONS, BookBox, pick_poses, place_poses, slot_center
from services.motion.ik import (
    IKResult,
    closed_form,
    flange_offset,
    ik_solutions,
    polished,
    pose_error,
    posture_cost,
    random_restarts,
    solve_ik,
)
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


def test_the_closed_form_finds_the_posture_a_pose_came_from(arm):
    """Forward kinematics, then the closed form at the same seventh joint: one of its solutions is the
    posture itself, each one reaches the pose. It cannot see postures with the elbow nearly straight
    (joint 4 above about -0.47 rad): those are left out here, and ik_solutions descends for them. At the
    shoulder's singularity (joint 2 at zero) it splits the turn between joints 1 and 3 its own way."""
    offset = flange_offset(arm, arm.tool_frame_id)
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 300:
        q = rng.uniform(Q_MIN, Q_MAX)
        if q[3] > -0.5:
            continue
        target = tool_pose(arm, q)
        solutions = closed_form(target, offset, q[6], q, arm.limits)
        assert len(solutions) > 0
        if abs(q[1]) > 0.01:
            assert any(np.max(np.abs(s - q)) < 1e-6 for s in solutions), q
        data = arm.model.createData()
        for s in solutions:  # polished where the closed form loses digits (near a singularity)
            assert_solves(arm, IKResult(True, polished(arm, data, s, target, (POS_TOL, ROT_TOL)), 0.0, 0.0, 0), target)
        checked += 1


def test_a_frame_that_does_not_move_with_the_last_joint_is_left_to_the_descent(arm):
    elbow = arm.model.getFrameId("panda_link4")
    assert flange_offset(arm, elbow) is None
    q = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    target = data.oMf[elbow].copy()
    solutions = ik_solutions(arm, target, q + 0.05, frame_id=elbow)
    assert solutions, "the descent reaches a pose of the elbow"
    assert pose_error(arm, data, solutions[0], target, elbow)[0] <= POS_TOL


def test_the_solutions_for_the_shelf_are_as_comfortable_as_the_random_search_they_replace(arm, cell):
    """Over every grasp and place pose of the shelf, the closed form's sweep with a descent from the
    preferred posture is at least as comfortable on average as the search it replaced (a descent from
    there and forty from random postures), and never more than 3% less at one pose (at the shoulder's
    singularity the random descents find a better split between joints 1 and 3; taking it cost 3.7%
    more robot time on test_primitives_in_sim's plans, so it is not taken)."""
    home = np.array(cell.poses.home)
    data = arm.model.createData()
    book = BookBox.of(cell.books[0])
    ratios = []
    for rotation in sorted(TOOL_ROTATIONS):
        for slot in range(cell.shelf.num_slots):
            grasp = pick_poses(cell.shelf, slot_center(cell.shelf, slot, book), book, rotation).grasp
            place = place_poses(cell.shelf, slot, book, rotation).place
            for target in (grasp, place):
                solutions = ik_solutions(arm, target, home)
                costs = [posture_cost(q, home, arm.limits) for q in solutions]
                assert costs and costs == sorted(costs)
                for q in solutions:
                    assert_solves(arm, IKResult(True, q, 0.0, 0.0, 0), target)
                searched = random_restarts(arm, data, target, arm.tool_frame_id, None, 40, POS_TOL, ROT_TOL)
                first = solve_ik(arm, target, home, max_restarts=0)
                searched += [first.q] if first.success else []
                ratios.append(costs[0] / min(posture_cost(q, home, arm.limits) for q in searched))
    assert np.mean(ratios) <= 1.0
    assert max(ratios) <= 1.03
