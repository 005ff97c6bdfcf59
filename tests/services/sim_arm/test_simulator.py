"""The simulator in real MuJoCo physics: scripted grasps, slips, resets, disturbances and bad requests."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.arm import CaptureRequest, GripperGrasp, GripperMove, JointTrajectory, TrajectorySample
from schemas.config import BookClassConfig, BookConfig
from schemas.sim import SimFault
from services.sim_arm.gripper import GRIPPER_SQUEEZE_S
from services.sim_arm.scene import book_body
from services.sim_arm.simulator import SimError, Simulator, SlotBlocked
from sonrt.config import load_cell_config
from sonrt.robot_model import FR3_Q_MAX, FR3_Q_MIN, Q_MAX, V_MAX
from tests.cell import cell_config_with
from tests.services.sim_arm.scripted import PlanError, ScriptedArm


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


def _layout_with(src: int, dst: int) -> list[str | None]:
    """R in `src`, G and B in two other slots, `dst` empty."""
    layout: list[str | None] = [None] * 6
    layout[src] = "R"
    others = [s for s in range(6) if s not in (src, dst)]
    layout[others[0]], layout[others[-1]] = "G", "B"
    return layout


@pytest.mark.parametrize("src", range(6))
def test_scripted_pick_and_place_moves_the_book_upright_into_the_empty_slot(sim: Simulator, src: int) -> None:
    dst = (src + 4) % 6  # across rows, except 2 -> 0 and 5 -> 3 along a row
    layout = _layout_with(src, dst)
    assert sim.reset(layout=layout) == layout
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size

    assert arm.pick(src, size)
    assert sim.held_book() == "book_r"
    arm.place(dst, size)

    expected = list(layout)
    expected[src], expected[dst] = None, "R"
    truth = sim.truth()
    assert truth.layout == expected
    moved = next(b for b in truth.books if b.id == "book_r")
    assert moved.slot == dst and moved.upright
    assert arm.contacts == []  # the hand touched only the book it carried


def test_a_book_set_down_on_its_other_end_stands_in_its_slot(sim: Simulator) -> None:
    sim.reset(layout=[None, "R", None, None, None, None])
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size
    assert arm.pick(1, size)
    arm.turn_hand()  # as a planner may, to reach the next pose more comfortably
    arm.place(4, size)
    book = sim.truth().books[0]
    assert sim.truth().layout == [None, None, None, None, "R", None]
    assert book.slot == 4 and book.upright
    assert sim.data.xmat[sim.model.body(book_body("book_r")).id][8] < -0.98  # it really is upside down


def test_injected_slip_drops_the_book_out_of_its_slot_during_the_transfer(sim: Simulator) -> None:
    layout = ["R", None, None, None, "G", None]
    sim.reset(layout=layout)
    sim.inject_fault(SimFault(slip_next_grasp=True))
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size

    assert arm.pick(0, size)  # the grasp itself succeeds; the pads let go on the way
    arm.place(2, size)

    truth = sim.truth()
    dropped = next(b for b in truth.books if b.id == "book_r")
    assert dropped.slot is None
    assert truth.layout == [None, None, None, None, "G", None]
    assert dropped.position[2] < sim.cell.shelf.row_board_z[1]  # it fell to the floor
    assert not sim.faults().slip_next_grasp  # the fault was used up by that grasp


def test_a_lift_slip_lets_the_book_fall_back_into_its_slot(sim: Simulator) -> None:
    """An incomplete grasp: the book slides out of the fingers as it is lifted, so the hand leaves
    without it (the fingers close on nothing) and the book still stands in its slot."""
    layout = ["R", None, None, None, "G", None]
    sim.reset(layout=layout)
    sim.inject_fault(SimFault(slip_next_grasp=True, slip_when="lift"))
    assert sim.faults().slip_when == "lift"
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size

    assert arm.pick(0, size)  # the grasp closes on the book...
    assert sim.held_book() is None and sim.gripper_width() < 0.005  # ...which is gone after the lift
    truth = sim.truth()
    assert truth.layout == layout
    assert next(b for b in truth.books if b.id == "book_r").upright
    assert not sim.faults().slip_next_grasp
    assert arm.pick(0, size) and sim.held_book() == "book_r"  # a second grasp holds


def test_reset_by_seed_is_deterministic(sim: Simulator) -> None:
    first = sim.reset(seed=11)
    positions = [b.position for b in sim.truth().books]
    sim.reset(seed=3)
    assert sim.reset(seed=11) == first
    np.testing.assert_allclose([b.position for b in sim.truth().books], positions, atol=1e-9)
    layouts = {tuple(sim.reset(seed=s)) for s in range(6)}
    assert len(layouts) > 1
    for layout in layouts:
        assert sorted(t for t in layout if t) == ["B", "G", "R"]


def test_reset_with_a_layout_puts_each_book_upright_in_its_slot(sim: Simulator) -> None:
    layout = ["G", "B", None, "R", None, None]
    assert sim.reset(layout=layout) == layout
    truth = sim.truth()
    for book in truth.books:
        assert book.upright
        assert layout[book.slot] == book.color
        np.testing.assert_allclose(book.position, sim.slot_pose(book.slot, book.id), atol=2e-3)
    state = sim.arm_state()
    assert state.q == pytest.approx(sim.cell.poses.home, abs=1e-3)
    assert state.gripper_width == pytest.approx(0.08, abs=1e-3)


@pytest.mark.parametrize(
    "layout, message",
    [
        (["R", "R", None, None, None, None], "no more books of class 'R'"),
        (["X", None, None, None, None, None], "unknown class 'X'"),
        (["R", None], "a layout has 6 slots"),
    ],
)
def test_reset_rejects_impossible_layouts(sim: Simulator, layout: list, message: str) -> None:
    with pytest.raises(SimError, match=message):
        sim.reset(layout=layout)


def test_disturb_moves_a_book_like_a_person(sim: Simulator) -> None:
    sim.reset(layout=["R", "G", None, None, "B", None])
    assert sim.disturb(0, 5) == [None, "G", None, None, "B", "R"]
    assert sim.truth().layout == [None, "G", None, None, "B", "R"]


def test_a_person_takes_a_book_away_knocks_one_over_and_puts_them_back(sim: Simulator) -> None:
    sim.reset(layout=["R", "G", None, None, "B", None])
    assert sim.disturb(0, None, "take") == [None, "G", None, None, "B", None]
    taken = next(b for b in sim.truth().books if b.color == "R")
    assert taken.slot is None and taken.upright and taken.position[0] < 0  # on the floor behind the robot
    assert sim.disturb(4, None, "knock") == [None, "G", None, None, None, None]
    fallen = next(b for b in sim.truth().books if b.color == "B")
    # lying on its side where it stood, settled by physics on the board: its thickness (35 mm) is its height now
    board = sim.cell.shelf.slot_floor(4)[2]
    assert not fallen.upright and fallen.position[2] == pytest.approx(board + 0.0175, abs=0.003)
    assert abs(fallen.position[1] - sim.cell.shelf.slot_floor(4)[1]) < 0.005
    with pytest.raises(SimError, match="slot 1 is occupied"):
        sim.disturb(None, 1, "return", "B")
    assert sim.disturb(None, 4, "return", "B") == [None, "G", None, None, "B", None]
    assert sim.disturb(None, 2, "return") == [None, "G", "R", None, "B", None]
    with pytest.raises(SimError, match="no book is out of its slots"):
        sim.disturb(None, 3, "return")


@pytest.mark.parametrize(
    "src, dst, message",
    [(2, 3, "slot 2 holds no upright book"), (0, 1, "slot 1 is occupied"), (0, 6, "outside 0..5"), (0, 0, "same slot")],
)
def test_disturb_rejects_bad_moves(sim: Simulator, src: int, dst: int, message: str) -> None:
    sim.reset(layout=["R", "G", None, None, "B", None])
    with pytest.raises(SimError, match=message):
        sim.disturb(src, dst)
    assert sim.truth().layout == ["R", "G", None, None, "B", None]


def test_disturb_cannot_put_a_book_where_the_hand_is(sim: Simulator) -> None:
    """The hand closed on nothing in an empty slot (a missed grasp): a person cannot put a book there,
    and nothing moves."""
    sim.reset(layout=["R", "G", None, None, None, None])
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size
    sim.gripper_move(GripperMove(width=0.075))
    grasp = arm.grasp_point(2, size)
    arm.joint_move(arm.ik(np.array([arm.retract_x(size), grasp[1], grasp[2]]), None))
    arm.line_to(grasp)
    sim.gripper_move(GripperMove(width=0.0))
    q = arm.q()
    with pytest.raises(SlotBlocked, match="slot 2 is blocked by the robot .*finger"):
        sim.disturb(1, 2)
    assert sim.truth().layout == ["R", "G", None, None, None, None]
    np.testing.assert_allclose(arm.q(), q, atol=1e-3)


def test_the_collision_reflex_stops_a_held_book_at_a_book_in_the_way(sim: Simulator) -> None:
    """A book is where the held one is being inserted: the arm stops at the first push, leaving it standing."""
    sim.reset(layout=["R", None, "G", None, None, None])
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size
    assert arm.pick(0, size)
    grasp = arm.grasp_point(2, size)
    arm.line_to(np.array([arm.retract_x(size), grasp[1], grasp[2]]))
    with pytest.raises(PlanError, match="stopped by the collision reflex.*held book was pushed"):
        arm.line_to(grasp)
    stopped_at = arm.q()
    sim.idle(0.5)
    np.testing.assert_allclose(arm.q(), stopped_at, atol=2e-3)  # it holds where it stopped
    g = next(b for b in sim.truth().books if b.id == "book_g")
    assert g.slot == 2 and g.upright
    np.testing.assert_allclose(g.position, sim.slot_pose(2, "book_g"), atol=5e-3)  # barely nudged
    assert sim.held_book() == "book_r"
    arm.line_to(np.array([arm.retract_x(size), grasp[1], grasp[2]]))  # and backs out from there
    assert sim.held_book() == "book_r"


def test_a_stop_request_stops_the_trajectory_in_flight_where_the_arm_is(sim: Simulator) -> None:
    sim.reset(seed=0)
    start = np.array(sim.arm_state().q)
    goal = start + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert not sim.request_stop("nothing is moving")  # no trajectory in flight: nothing to stop
    begun = sim.sim_time
    # as the stop request's thread would, half a second into the motion
    remove = sim.add_step_listener(
        lambda: sim.sim_time - begun > 0.5 and sim.request_stop("cancelled by request"), 0.01
    )
    try:
        reply = sim.execute(_trajectory(start.tolist(), goal, 3.0))
    finally:
        remove()
    assert not reply.ok and reply.stopped
    assert reply.error.startswith("stopped on request at t=0.5") and "cancelled by request" in reply.error
    stopped_at = np.array(reply.final_q)
    assert 0.02 < stopped_at[0] - start[0] < 0.3  # part of the way, not the whole 0.6 rad
    sim.idle(0.5)
    np.testing.assert_allclose(sim.arm_state().q, stopped_at, atol=2e-3)  # and it holds there
    assert sim.execute(_trajectory(sim.arm_state().q, goal, 3.0)).ok  # the next trajectory runs


def test_a_free_carry_does_not_trip_the_reflex(sim: Simulator) -> None:
    sim.reset(layout=["R", None, None, None, None, None])
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size
    assert arm.pick(0, size)
    arm.place(4, size)  # raises PlanError on any stop
    assert sim.truth().layout == [None, None, None, None, "R", None]


def _trajectory(start: list[float], goal: np.ndarray, duration: float) -> JointTrajectory:
    return JointTrajectory(
        samples=[TrajectorySample(t=0.0, q=list(start)), TrajectorySample(t=duration, q=goal.tolist())]
    )


def test_execute_rejects_position_limit_violations_at_once(sim: Simulator) -> None:
    sim.reset(seed=0)
    start = sim.arm_state()
    goal = np.array(start.q)
    goal[3] = Q_MAX[3] + 0.1
    reply = sim.execute(_trajectory(start.q, goal, 2.0))
    assert not reply.ok and "panda_joint4" in reply.error and "outside its limits" in reply.error
    assert reply.duration_s == 0.0 and sim.sim_time == start.sim_time


def test_execute_rejects_velocity_limit_violations_at_once(sim: Simulator) -> None:
    sim.reset(seed=0)
    start = sim.arm_state()
    goal = np.array(start.q)
    goal[0] += 0.5
    reply = sim.execute(_trajectory(start.q, goal, 0.5 / (V_MAX[0] * 1.5)))
    assert not reply.ok and "panda_joint1" in reply.error and "over its limit" in reply.error
    assert sim.sim_time == start.sim_time


def test_execute_rejects_a_trajectory_that_starts_away_from_the_arm(sim: Simulator) -> None:
    sim.reset(seed=0)
    start = np.array(sim.arm_state().q)
    reply = sim.execute(_trajectory((start + 0.3).tolist(), start + 0.3, 2.0))
    assert not reply.ok and "starts 0.300 rad from the arm's position" in reply.error


def test_execute_tracks_a_smooth_motion_and_reports_the_error(sim: Simulator) -> None:
    sim.reset(seed=0)
    start = np.array(sim.arm_state().q)
    goal = start + np.array([0.4, 0.2, -0.3, 0.3, 0.2, -0.2, 0.5])
    samples = []
    for s in np.linspace(0.0, 1.0, 51):
        blend, rate = 3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / 2.0
        q, dq = start + blend * (goal - start), rate * (goal - start)
        samples.append(TrajectorySample(t=2.0 * s, q=q.tolist(), dq=dq.tolist()))
    reply = sim.execute(JointTrajectory(samples=samples))
    assert reply.ok and reply.error is None
    assert reply.final_q == pytest.approx(goal.tolist(), abs=2e-3)
    assert 0.0 < reply.max_tracking_error < 0.01
    assert 1.99 <= reply.duration_s <= 2.6
    assert sim.truth().max_tracking_error == reply.max_tracking_error  # the truth keeps the worst since the reset


def test_the_reflex_stops_the_hand_pressing_into_the_shelf_and_reports_the_contact(sim: Simulator) -> None:
    sim.reset(layout=[None] * 6)
    arm = ScriptedArm(sim)
    grasp = arm.grasp_point(1, sim.cell.books[0].size)
    arm.joint_move(arm.ik(grasp - [0.12, 0, 0], None))
    arm.line_to(grasp)
    assert arm.contacts == []
    with pytest.raises(PlanError, match="stopped by the collision reflex.*lagged its command"):
        arm.line_to(grasp - [0, 0, grasp[2] - sim.cell.shelf.row_board_z[0] + 0.01])  # fingers 1 cm into the board
    parts = {(c.robot_part, c.other) for c in arm.contacts}
    assert ("panda_leftfinger", "shelf_board0") in parts, parts
    assert "panda_leftfinger-shelf_board0" in sim.truth().arm_contacts  # benchmarks count them from the truth
    sim.reset(layout=[None] * 6)
    assert sim.truth().arm_contacts == [] and sim.truth().max_tracking_error == 0.0


def test_grasp_on_nothing_closes_and_holds_nothing(sim: Simulator) -> None:
    sim.reset(layout=[None] * 6)
    reply = sim.gripper_grasp(GripperGrasp(width=0.035, force=30.0))
    assert not reply.holding
    assert reply.width < 0.002
    full_force = sim.gripper_grasp(GripperGrasp(width=0.035, force=70.0))
    assert -0.002 < full_force.width < 0.002, "empty fingers must stop at closed, not cross"


def test_an_empty_grasp_closes_at_the_commanded_speed_and_reports_its_time(sim: Simulator) -> None:
    """Fingers that lag the ramp while still moving are accelerating, not blocked: the hand must not
    take that for an object and snap shut faster than it was asked to."""
    sim.reset(layout=[None] * 6)
    sim.gripper_move(GripperMove(width=0.08, speed=0.1))
    reply = sim.gripper_grasp(GripperGrasp(width=0.035, speed=0.1, force=70.0))
    assert not reply.holding
    travel_s = 0.08 / 0.1
    assert travel_s <= reply.duration_s <= travel_s + GRIPPER_SQUEEZE_S + 0.25, reply.duration_s


def test_gripper_move_reports_how_long_the_fingers_took(sim: Simulator) -> None:
    sim.reset(layout=[None] * 6)
    sim.gripper_move(GripperMove(width=0.02, speed=0.1))
    reply = sim.gripper_move(GripperMove(width=0.06, speed=0.1))
    assert 0.04 / 0.1 <= reply.duration_s <= 0.04 / 0.1 + 0.2, reply.duration_s


def test_gripper_move_reaches_the_width(sim: Simulator) -> None:
    sim.reset(layout=[None] * 6)
    reply = sim.gripper_move(GripperMove(width=0.05, speed=0.1))
    assert reply.width == pytest.approx(0.05, abs=1e-3)
    assert not reply.holding


def test_books_of_a_class_outside_the_target_can_be_added() -> None:
    cell = load_cell_config()
    extra = BookConfig(id="book_y", cls="Y", size=(0.03, 0.12, 0.18), mass=0.25)
    cell = cell.model_copy(
        update={
            "classes": {**cell.classes, "Y": BookClassConfig(rgba=(0.9, 0.8, 0.1, 1.0))},
            "books": [*cell.books, extra],
        }
    )
    sim = Simulator(cell)
    assert sim.reset(layout=["R", "Y", None, None, None, "B"]) == ["R", "Y", None, None, None, "B"]
    book = next(b for b in sim.truth().books if b.id == "book_y")
    assert book.color == "Y" and book.slot == 1 and book.upright
    assert sorted(b.id for b in sim.truth().books) == ["book_b", "book_r", "book_y"]  # the unused G waits off-shelf


def test_lost_frames_and_a_noise_burst_count_down_frame_by_frame(sim: Simulator) -> None:
    sim.reset(layout=["R", "G", None, None, "B", None])
    sim.inject_fault(SimFault(lose_frames=2, noise_burst_frames=1, noise_burst_depth=0.05))
    assert [sim.frame_lost() for _ in range(3)] == [True, True, False]
    request = CaptureRequest(depth=True)
    burst, calm = (np.frombuffer(sim.capture(request).depth, np.float32) for _ in range(2))
    seen = (burst > 0) & (calm > 0)
    assert np.std(burst[seen] - calm[seen]) > 0.005  # centimeters of noise at half a meter, then none on top
    assert sim.faults().noise_burst_frames == 0 and sim.faults().lose_frames == 0


def test_a_person_brings_books_the_cell_does_not_own(sim: Simulator) -> None:
    sim.reset(layout=["R", "G", None, None, "B", None])
    assert sim.disturb(None, 2, "add", "R") == ["R", "G", "R", None, "B", None]
    assert sim.disturb(None, 3, "add", "grey") == ["R", "G", "R", "grey", "B", None]
    with pytest.raises(SimError, match="no book of class 'R' the cell does not own is left"):
        sim.disturb(None, 5, "add", "R")
    assert sim.disturb(3, None, "take") == ["R", "G", "R", None, "B", None]
    assert sim.reset(layout=["R", "G", None, None, "B", None]) == [
        "R",
        "G",
        None,
        None,
        "B",
        None,
    ]  # strangers gone again


def test_an_fr3_cells_simulator_has_its_joint_ranges_and_refuses_beyond_them(tmp_path) -> None:
    fr3 = Simulator(cell=load_cell_config(cell_config_with(tmp_path, robot="fr3")))
    joint6 = fr3.model.joint("panda_joint6")
    np.testing.assert_allclose(joint6.range, [FR3_Q_MIN[5], FR3_Q_MAX[5]])
    start = fr3.arm_state()
    goal = np.array(start.q)
    goal[5] = 0.3  # a Panda's joint 6 goes there, an FR3's does not
    reply = fr3.execute(_trajectory(start.q, goal, 2.0))
    assert not reply.ok and "panda_joint6" in reply.error and "outside its limits" in reply.error
