"""motion as a user runs it, planned and executed over Zenoh: a real process of the whole cell the
end-to-end tests share (tests/cell.py, reset before this module; its executive idle)."""

from __future__ import annotations

import threading

import pytest

from schemas.arm import JointTrajectory
from schemas.keys import Keys
from schemas.motion import BookObstacle, MotionExecuteReply, MotionPlanReply, MotionRequest
from schemas.sim import LayoutReply, SimReset, SimTruth, SimTruthRequest
from services.motion.executor import ExecutionError
from services.motion.grasps import BookBox, slot_center
from services.motion.service import ZenohArm
from sonrt.bus import RequestFailed, ServiceNode, open_session, request
from sonrt.config import load_cell_config
from tests.cell import WHOLE

pytestmark = pytest.mark.e2e
KEYS = Keys(WHOLE)
CELL = load_cell_config()
BOOK = BookBox.of(CELL.books[0])


@pytest.fixture(scope="module")
def session(whole_cell):
    whole_cell.reset_cell()
    session = whole_cell.started.session()
    try:
        yield session
    finally:
        session.close()


def center(slot):
    return tuple(float(v) for v in slot_center(CELL.shelf, slot, BOOK))


def test_plan_only_returns_checked_trajectories(session):
    plan = request(session, KEYS.motion_plan, MotionRequest(primitive="view", row=0), MotionPlanReply, timeout_s=30)
    assert plan.duration_s > 0 and plan.steps[0].trajectory is not None
    assert plan.checks and all("collision-free" in c for c in plan.checks)


def test_pick_and_place_over_the_bus_moves_the_book(session):
    request(session, KEYS.sim_reset, SimReset(layout=["R", None, "G", None, None, None]), LayoutReply)
    neighbour = [BookObstacle(centroid=center(2))]
    place = MotionRequest(primitive="place", slot=4, obstacles=neighbour)  # planned while the pick runs
    streamed: list[bytes] = []
    arrived = threading.Condition()

    def on_trajectory(sample) -> None:
        with arrived:
            streamed.append(sample.payload.to_bytes())
            arrived.notify_all()

    subscriber = session.declare_subscriber(KEYS.motion_trajectories, on_trajectory)
    try:
        picked = request(
            session,
            KEYS.motion_execute,
            MotionRequest(primitive="pick", centroid=center(0), obstacles=neighbour, then=place),
            MotionExecuteReply,
            timeout_s=120,
        )
        sent = [step.trajectory for step in picked.plan.steps if step.kind == "trajectory"]
        with arrived:
            arrived.wait_for(lambda: len(streamed) >= len(sent), timeout=10)
    finally:
        subscriber.undeclare()
    assert [s.ok for s in picked.steps] == [True] * 4 and picked.contacts == []
    assert [JointTrajectory.model_validate_json(raw) for raw in streamed] == sent  # every one, for the recorder
    assert not picked.planned_ahead
    placed = request(session, KEYS.motion_execute, place, MotionExecuteReply, timeout_s=120)
    assert placed.executed_duration_s > 0 and placed.contacts == []
    # the plan made ahead, from where the pick's plan ended (the arm stood within the contract's settle of it)
    assert placed.planned_ahead and placed.plan.steps[0].trajectory.samples[0].q == picked.plan.final_q()
    truth = request(session, KEYS.sim_truth, SimTruthRequest(), SimTruth)
    assert truth.layout == [None, None, "G", None, "R", None]


def test_a_place_other_than_the_one_planned_ahead_is_planned_anew(session):
    request(session, KEYS.sim_reset, SimReset(layout=["R", None, None, None, None, None]), LayoutReply)
    expected = MotionRequest(primitive="place", slot=4)
    picked = request(
        session,
        KEYS.motion_execute,
        MotionRequest(primitive="pick", centroid=center(0), then=expected),
        MotionExecuteReply,
        timeout_s=120,
    )
    assert all(s.ok for s in picked.steps)
    asked = MotionRequest(primitive="place", slot=5)
    placed = request(session, KEYS.motion_execute, asked, MotionExecuteReply, timeout_s=120)
    assert not placed.planned_ahead and placed.contacts == []
    truth = request(session, KEYS.sim_truth, SimTruthRequest(), SimTruth)
    assert truth.layout == [None, None, None, None, None, "R"]


def test_grasping_nothing_is_an_arm_error(session):
    request(session, KEYS.sim_reset, SimReset(layout=[None, "G", None, None, None, None]), LayoutReply)
    with pytest.raises(RequestFailed) as error:
        request(
            session,
            KEYS.motion_execute,
            MotionRequest(primitive="pick", centroid=center(3)),
            MotionExecuteReply,
            timeout_s=120,
        )
    assert error.value.kind == "arm_error" and "grasp" in error.value.message


def test_an_arm_that_does_not_answer_is_unreachable_not_a_failed_step(router_endpoint):
    """No arm on the bus (gone, or cut off): motion says so with its own kind, which the executive reads as
    the arm lost (pause), where a step the arm failed is an arm_error (the job's to handle)."""
    node = ServiceNode("motion", session=open_session(connect=[router_endpoint]), cell="noarm")
    try:
        trajectory = JointTrajectory.model_validate(
            {"samples": [{"t": 0.0, "q": [0.0] * 7}, {"t": 0.5, "q": [0.0] * 7}]}
        )
        with pytest.raises(ExecutionError) as error:
            ZenohArm(node, node.keys).execute(trajectory)
    finally:
        node.close()
    assert error.value.unreachable and not error.value.stopped and "timeout" in str(error.value)


@pytest.mark.parametrize(
    "message, kind, words",
    [
        (MotionRequest(primitive="pick", centroid=(1.6, 0.0, 0.6)), "unreachable", "no IK solution"),
        (MotionRequest(primitive="place", slot=9), "invalid_request", "slot 9"),
        (MotionRequest(primitive="place", slot=1, obstacles=[BookObstacle(centroid=center(1))]), "collision", ""),
    ],
)
def test_impossible_requests_are_clear_errors(session, message, kind, words):
    with pytest.raises(RequestFailed) as error:
        request(session, KEYS.motion_plan, message, MotionPlanReply, timeout_s=60)
    assert error.value.kind == kind and words in error.value.message


def test_malformed_payload_is_rejected_and_it_keeps_serving(session):
    replies = list(session.get(KEYS.motion_plan, payload=b'{"primitive": "pick"}', timeout=10))
    assert len(replies) == 1 and replies[0].err is not None
    assert b"centroid" in replies[0].err.payload.to_bytes()
    assert request(session, KEYS.motion_plan, MotionRequest(primitive="home"), MotionPlanReply, timeout_s=30).steps
