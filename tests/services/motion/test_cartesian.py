import numpy as np
import pinocchio as pin
import pytest

from schemas.settings import MotionSettings
from services.motion.cartesian import MAX_DRIFT, CartesianError, line_drift, straight_line, tool_positions
from services.motion.grasps import BookBox, pick_poses, place_poses, slot_center
from services.motion.ik import ik_solutions
from services.motion.trajectory import Limits, joint_motion, limit_ratios, limit_violations
from tests.services.motion.conftest import tool_pose

FINE = 0.001
LIMITS = Limits.official(1.0, MotionSettings.model_construct().limit_share)  # motion's defaults


@pytest.mark.parametrize("slot", [0, 4])
def test_shelf_lines_stay_on_the_line_and_within_limits(arm, cell, slot):
    book = BookBox.of(cell.books[0])
    poses = pick_poses(cell.shelf, slot_center(cell.shelf, slot, book), book, "fingers_up")
    q_grasp = ik_solutions(arm, poses.grasp, np.array(cell.poses.home))[0]
    for q_start, goal in ((q_grasp, poses.pre_grasp), (q_grasp, poses.lift)):
        samples = straight_line(arm, q_start, goal, LIMITS, period=FINE)  # at full speed, sampled every ms
        assert limit_violations(samples, LIMITS) == []
        tool_speed = np.linalg.norm(np.diff(tool_positions(arm, samples.q), axis=0), axis=1) / FINE
        assert np.max(tool_speed) <= LIMITS.tool[0] * 1.001
        assert line_drift(arm, samples, tool_pose(arm, q_start), goal) <= MAX_DRIFT
        end = tool_positions(arm, samples.q[-1:])[0]
        assert np.linalg.norm(end - goal.translation) < 1e-4
        assert np.allclose(samples.dq[0], 0) and np.allclose(samples.dq[-1], 0, atol=1e-6)


def test_every_line_of_every_slot_is_followable(arm, cell):
    """Approach, lift and retreat of each pick, insert, lower and retreat of each place."""
    book = BookBox.of(cell.books[0])
    home = np.array(cell.poses.home)
    for slot in range(cell.shelf.num_slots):
        for poses in (
            pick_poses(cell.shelf, slot_center(cell.shelf, slot, book), book, "fingers_up"),
            place_poses(cell.shelf, slot, book, "fingers_up"),
        ):
            lines = poses.lines()
            q = ik_solutions(arm, lines[0][1], home)[0]
            for name, start, goal in lines:
                samples = straight_line(arm, q, goal, LIMITS)
                assert line_drift(arm, samples, start, goal) <= MAX_DRIFT, (slot, name)
                q = samples.end


def test_a_line_out_of_reach_is_refused(arm, cell):
    q = np.array(cell.poses.home)
    start = tool_pose(arm, q)
    goal = pin.SE3(start.rotation, start.translation + np.array([1.0, 0.0, 0.0]))  # 1 m further: beyond reach
    with pytest.raises(CartesianError):
        straight_line(arm, q, goal, LIMITS)


def test_a_line_runs_as_fast_as_the_joints_allow_and_no_faster(arm, cell):
    """A 10 cm approach is timed at the tool's limits and slowed only as far as the joint limits ask:
    the binding joint bound is nearly reached (no needless margin), none is exceeded."""
    book = BookBox.of(cell.books[0])
    poses = pick_poses(cell.shelf, slot_center(cell.shelf, 1, book), book, "fingers_up")
    q_grasp = ik_solutions(arm, poses.grasp, np.array(cell.poses.home))[0]
    samples = straight_line(arm, q_grasp, poses.pre_grasp, LIMITS)
    ratios = limit_ratios(samples, LIMITS)
    assert max(ratios.values()) <= 1 + 1e-6
    slow = straight_line(arm, q_grasp, poses.pre_grasp, LIMITS.slowed(0.5))
    assert samples.duration < 0.7 * slow.duration


def test_a_flying_line_ends_moving_along_the_line_and_a_joint_motion_takes_over(arm, cell):
    book = BookBox.of(cell.books[0])
    poses = pick_poses(cell.shelf, slot_center(cell.shelf, 1, book), book, "fingers_up")
    q_grasp = ik_solutions(arm, poses.grasp, np.array(cell.poses.home))[0]
    line = straight_line(arm, q_grasp, poses.pre_grasp, LIMITS, period=FINE, flying=0.7)
    assert np.allclose(line.dq[0], 0)
    end = tool_positions(arm, line.q[-2:])
    speed = np.linalg.norm(end[1] - end[0]) / FINE
    assert 0.1 < speed <= LIMITS.tool[0]
    direction = (poses.pre_grasp.translation - poses.grasp.translation) / np.linalg.norm(
        poses.pre_grasp.translation - poses.grasp.translation
    )
    assert np.dot(end[1] - end[0], direction) > 0.99 * np.linalg.norm(end[1] - end[0])  # still along the line
    on = joint_motion([line.end, np.array(cell.poses.home)], LIMITS, period=FINE, v_start=line.dq[-1])
    assert limit_violations(line.then(on), LIMITS) == []  # no jump in velocity where they join
