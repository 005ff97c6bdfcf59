import numpy as np
import pytest

from schemas.motion import DEFAULT_SPEED_FACTOR, MotionRequest
from schemas.settings import MotionSettings
from services.motion.cartesian import tool_positions
from services.motion.collision import CollisionScene, shelf_boxes
from services.motion.grasps import FINGER_INSERTION, FRONT_CLEARANCE, BookBox, slot_center
from services.motion.primitives import Planner, PlanningError, arm_with_fingers
from services.motion.trajectory import Limits, limit_violations
from sonrt.config import load_cell_config
from sonrt.robot_model import FR3_LIMITS, GRIPPER_MAX_WIDTH, PANDA_LIMITS

CELL = load_cell_config()
BOOK = BookBox.of(CELL.books[0])
HOME = np.array(CELL.poses.home)


@pytest.fixture(scope="module")
def planner():
    return Planner(CELL)


def neighbours(*slots):
    return {f"book{s}": (slot_center(CELL.shelf, s, BOOK), BOOK) for s in slots}


def assert_executable(plan, q_start, speed_factor=DEFAULT_SPEED_FACTOR, joints=PANDA_LIMITS):
    limits = Limits.official(speed_factor, MotionSettings.model_construct().limit_share, joints=joints)
    trajectories = plan.trajectories
    np.testing.assert_allclose(trajectories[0].start, q_start, atol=1e-9)
    for before, after in zip(trajectories, trajectories[1:]):
        np.testing.assert_allclose(before.end, after.start, atol=1e-9)  # no jump between steps
    for trajectory in trajectories:
        assert limit_violations(trajectory, limits) == []
        assert np.allclose(trajectory.dq[0], 0) and np.allclose(trajectory.dq[-1], 0, atol=1e-6)
    assert plan.duration == pytest.approx(sum(t.duration for t in trajectories))
    assert all("collision-free" in check for check in plan.checks)


@pytest.mark.parametrize("source,target", [(0, 5), (4, 2)])
@pytest.mark.parametrize("strategy", ["direct", "via_home"])
def test_pick_then_place_plans_are_continuous_within_limits_and_checked(planner, source, target, strategy):
    others = neighbours(*[s for s in range(CELL.shelf.num_slots) if s not in (source, target)][:2])
    pick = planner.pick(HOME, slot_center(CELL.shelf, source, BOOK), BOOK, others, strategy=strategy, speed_factor=0.6)
    assert [s.kind for s in pick.steps] == ["gripper_move", "trajectory", "gripper_grasp", "trajectory"]
    assert pick.steps[2].width == BOOK.thickness
    assert pick.steps[3].holding and not pick.steps[1].holding
    assert_executable(pick, HOME, 0.6)
    place = planner.place(pick.end, target, BOOK, others, strategy=strategy, speed_factor=0.6)
    assert [s.kind for s in place.steps] == ["trajectory", "gripper_move", "trajectory"]
    assert place.steps[1].width == pytest.approx(planner.opening(BOOK))
    assert_executable(place, pick.end, 0.6)
    if strategy == "via_home":
        np.testing.assert_allclose(pick.end, HOME, atol=1e-9)
        np.testing.assert_allclose(place.end, HOME, atol=1e-9)


def test_an_fr3_cells_plans_keep_the_fr3s_limits():
    """The same shelf with an FR3 (cell.yaml's robot): its plans keep its ranges and its velocity envelope."""
    planner = Planner(CELL.model_copy(update={"robot": "fr3"}))
    pick = planner.pick(HOME, slot_center(CELL.shelf, 3, BOOK), BOOK, neighbours(4), speed_factor=1.0)
    assert_executable(pick, HOME, 1.0, FR3_LIMITS)
    place = planner.place(pick.end, 2, BOOK, neighbours(4), speed_factor=1.0)
    assert_executable(place, pick.end, 1.0, FR3_LIMITS)


def test_the_hand_opens_only_as_far_as_the_book_needs_and_never_closes_before_a_grasp(planner):
    clearance = planner.settings.finger_clearance_m
    assert planner.opening(BOOK) == pytest.approx(BOOK.thickness + 2 * clearance)
    assert planner.opening(BOOK) < GRIPPER_MAX_WIDTH
    centroid = slot_center(CELL.shelf, 1, BOOK)
    after_a_place = planner.pick(HOME, centroid, BOOK, {}, fingers=planner.opening(BOOK))
    assert after_a_place.steps[0].width == pytest.approx(planner.opening(BOOK))
    wide_open = planner.pick(HOME, centroid, BOOK, {}, fingers=GRIPPER_MAX_WIDTH)
    assert wide_open.steps[0].width == GRIPPER_MAX_WIDTH  # opening to less would be a closing
    thick = BookBox(0.07, BOOK.depth, BOOK.height)
    assert planner.opening(thick) == GRIPPER_MAX_WIDTH  # capped at the stroke
    assert all(
        step.speed == planner.settings.gripper_speed for step in after_a_place.steps if step.kind != "trajectory"
    )


def test_a_place_can_go_on_to_a_view_without_stopping_after_the_retreat(planner):
    pick = planner.pick(HOME, slot_center(CELL.shelf, 1, BOOK), BOOK, {})
    stopping = planner.place(pick.end, 3, BOOK, {})
    flying = planner.place(pick.end, 3, BOOK, {}, then_view=1)
    np.testing.assert_allclose(flying.end, planner.view_poses[1], atol=1e-9)
    assert_executable(flying, pick.end)
    view_after = planner.view(stopping.end, 1, {})
    assert flying.duration < stopping.duration + view_after.duration
    assert any("on to view row 1" in check for check in flying.checks)
    with pytest.raises(ValueError, match="row 5"):
        planner.place(pick.end, 3, BOOK, {}, then_view=5)


def test_transfers_fly_into_their_lines_and_are_faster_for_it(planner):
    stopping = Planner(CELL, settings=MotionSettings.model_construct(flying_share=0.0))
    centroid = slot_center(CELL.shelf, 4, BOOK)
    for make in (planner, stopping):
        pick = make.pick(HOME, centroid, BOOK, {})
        assert_executable(pick, HOME)
    fast, slow = planner.pick(HOME, centroid, BOOK, {}), stopping.pick(HOME, centroid, BOOK, {})
    assert fast.steps[1].trajectory.duration < slow.steps[1].trajectory.duration
    moving = np.linalg.norm(fast.steps[1].trajectory.dq, axis=1)
    assert np.min(moving[1:-1]) > 1e-3  # no stop at the pre-grasp (a rest-to-rest join has a sample at rest)


def test_direct_transfer_is_shorter_than_via_home(planner):
    durations = {}
    for strategy in ("direct", "via_home"):
        pick = planner.pick(HOME, slot_center(CELL.shelf, 1, BOOK), BOOK, {}, strategy=strategy)
        place = planner.place(pick.end, 3, BOOK, {}, strategy=strategy)
        durations[strategy] = pick.duration + place.duration
    assert durations["direct"] < durations["via_home"]


def test_held_book_path_is_recheckable_against_an_independent_scene(planner):
    """The retreat after a pick carries the book clear of the shelf: an independent check agrees."""
    pick = planner.pick(HOME, slot_center(CELL.shelf, 2, BOOK), BOOK, {})
    scene = CollisionScene(arm_with_fingers(BOOK.thickness), shelf_boxes(CELL.shelf), held_book=BOOK)
    carried = pick.steps[3].trajectory
    heights = tool_positions(scene.arm, carried.q)[:, 2]
    lifted = heights > heights[0] + 0.002  # at first the book stands on its board: touching it is no collision
    assert scene.check_path(carried.q[lifted]).ok


def test_a_book_out_of_reach_is_unreachable(planner):
    far = np.array([1.6, 0.0, 0.6])
    with pytest.raises(PlanningError) as error:
        planner.pick(HOME, far, BOOK, {})
    assert error.value.kind == "unreachable"


def test_placing_into_an_occupied_slot_is_a_collision(planner):
    pick = planner.pick(HOME, slot_center(CELL.shelf, 0, BOOK), BOOK, {})
    with pytest.raises(PlanningError) as error:
        planner.place(pick.end, 4, BOOK, neighbours(4))
    assert error.value.kind == "collision"


def test_view_poses_come_from_the_config(planner):
    for row, goal in enumerate(CELL.poses.views):
        plan = planner.view(HOME, row, {})
        np.testing.assert_allclose(plan.end, goal, atol=1e-9)
        assert_executable(plan, HOME)


def test_after_a_failed_grasp_the_hand_backs_straight_out_of_the_shelf(planner):
    """From the grasp configuration (fingers around where the book was), a view first retreats along -x."""
    pick = planner.pick(HOME, slot_center(CELL.shelf, 4, BOOK), BOOK, {})
    at_grasp = pick.steps[1].trajectory.end
    plan = planner.view(at_grasp, 0, neighbours(3, 5))
    assert plan.checks[0].startswith("back out of the shelf")
    path = tool_positions(planner.open_arm, plan.trajectories[0].q)
    out = int(np.argmax(path[:, 0] <= CELL.shelf.front_x - FRONT_CLEARANCE + 1e-6))  # first sample clear of the shelf
    assert out > 0
    backing = path[: out + 1]
    assert np.ptp(backing[:, 1]) < 0.005 and np.ptp(backing[:, 2]) < 0.005  # straight back, not sideways
    assert_executable(plan, at_grasp)


def test_a_view_with_a_book_in_hand_backs_the_book_out_of_the_shelf_first(planner):
    """A carry stopped part-way into slot 4: the look that follows backs out until the held book, not just
    the fingertips, is clear of the shelf, and the whole motion is checked with the book in the hand."""
    place = planner.place(HOME, 4, BOOK, {})
    inserting = place.steps[0].trajectory
    stopped_at = inserting.q[int(0.9 * len(inserting.q))]  # most of the way in
    request = MotionRequest(primitive="view", row=0, holding=True, book_size=(BOOK.thickness, BOOK.depth, BOOK.height))
    plan = planner.plan(request, stopped_at)
    assert plan.checks[0].startswith("back out of the shelf")
    path = tool_positions(planner.open_arm, plan.trajectories[0].q)
    book_clear_x = CELL.shelf.front_x - FRONT_CLEARANCE - (BOOK.depth - FINGER_INSERTION)
    out = int(np.argmax(path[:, 0] <= book_clear_x + 1e-3))
    assert out > 0 and np.ptp(path[: out + 1, 1]) < 0.005  # straight back along the row's normal
    held_scene = CollisionScene(arm_with_fingers(BOOK.thickness), shelf_boxes(CELL.shelf), BOOK)
    assert held_scene.check_path(plan.trajectories[0].q).ok
    assert_executable(plan, stopped_at)
