import numpy as np
import pinocchio as pin
import pytest

from services.motion.cartesian import MAX_DRIFT, CartesianError, line_drift, straight_line, tool_positions
from services.motion.grasps import BookBox, pick_poses, place_poses, slot_center
from services.motion.ik import ik_solutions
from services.motion.trajectory import Limits, limit_violations
from tests.services.motion.conftest import tool_pose

FINE = 0.001


@pytest.mark.parametrize("slot", [0, 4])
def test_shelf_lines_stay_on_the_line_and_within_limits(arm, cell, slot):
    book = BookBox.of(cell.books[0])
    poses = pick_poses(cell.shelf, slot_center(cell.shelf, slot, book), book, "fingers_up")
    q_grasp = ik_solutions(arm, poses.grasp, np.array(cell.poses.home))[0]
    limits = Limits.official(0.5)
    for q_start, goal in ((q_grasp, poses.pre_grasp), (q_grasp, poses.lift)):
        samples = straight_line(arm, q_start, goal, limits, 0.5, period=FINE)
        assert limit_violations(samples, limits) == []
        assert line_drift(arm, samples, tool_pose(arm, q_start), goal) <= MAX_DRIFT
        end = tool_positions(arm, samples.q[-1:])[0]
        assert np.linalg.norm(end - goal.translation) < 1e-4
        assert np.allclose(samples.dq[0], 0) and np.allclose(samples.dq[-1], 0, atol=1e-6)


def test_every_line_of_every_slot_is_followable(arm, cell):
    """Approach, lift and retreat of each pick, insert, lower and retreat of each place."""
    book = BookBox.of(cell.books[0])
    home = np.array(cell.poses.home)
    limits = Limits.official(0.5)
    for slot in range(cell.shelf.num_slots):
        for poses in (
            pick_poses(cell.shelf, slot_center(cell.shelf, slot, book), book, "fingers_up"),
            place_poses(cell.shelf, slot, book, "fingers_up"),
        ):
            lines = poses.lines()
            q = ik_solutions(arm, lines[0][1], home)[0]
            for name, start, goal in lines:
                samples = straight_line(arm, q, goal, limits, 0.5)
                assert line_drift(arm, samples, start, goal) <= MAX_DRIFT, (slot, name)
                q = samples.end


def test_a_line_out_of_reach_is_refused(arm, cell):
    q = np.array(cell.poses.home)
    start = tool_pose(arm, q)
    goal = pin.SE3(start.rotation, start.translation + np.array([1.0, 0.0, 0.0]))  # 1 m further: beyond reach
    with pytest.raises(CartesianError):
        straight_line(arm, q, goal, Limits.official(0.5), 0.5)
