"""The robot thread with a fake robot: a reflex and its recovery (franky-sim cannot raise one), a robot
lost mid-motion and the reconnection, state from the loop and from reads; the hand's `holding`; the
state clock; the version check's message."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from schemas.arm import GripperGrasp, GripperMove, JointTrajectory, TrajectorySample
from services.franka.follower import CYCLE_S, plan
from services.franka.gripper import GripperFailed, GripperReading, GripperWorker, holding
from services.franka.loop import ArmLoop, Reading, RobotFault, RobotGone
from services.franka.robot import version_error
from services.franka.service import StateClock
from sonrt.robot_model import FR3_LIMITS

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
WAIT_S = 30.0


class FakeRobot:
    """An arm that is where it is commanded; `fault_at` / `gone_at`: the cycle of a motion that raises."""

    def __init__(
        self, log: list[str], fault_at: int | None = None, gone_at: int | None = None, touch_at: int | None = None
    ):
        self.log, self.fault_at, self.gone_at, self.touch_at = log, fault_at, gone_at, touch_at
        self.q = HOME.copy()
        self.t = 0.0
        self.cycle = 0
        self.on_cycle: Callable[[int], object] | None = None  # called in the robot thread with each cycle's number

    def _reading(self) -> Reading:
        self.t += CYCLE_S
        touching = ("joint 4",) if self.touch_at is not None and self.cycle >= self.touch_at else ()
        return Reading(q=self.q.copy(), dq=np.zeros(7), time_s=self.t, contacts=touching)

    def read(self) -> Reading:
        self.log.append("read")
        return self._reading()

    def start_motion(self) -> FakeRobot:
        self.log.append("start_motion")
        self.cycle = 0
        return self

    def write(self, q: np.ndarray, finished: bool) -> None:
        self.cycle += 1
        if self.on_cycle is not None:
            self.on_cycle(self.cycle)
        if self.cycle == self.fault_at:
            self.fault_at = None
            raise RobotFault('libfranka: Move command aborted: motion aborted by reflex! ["cartesian_reflex"]')
        if self.cycle == self.gone_at:
            raise RobotGone("libfranka: UDP receive: Timeout")
        self.q = q.copy()

    def recover(self) -> None:
        self.log.append("recover")

    def close(self) -> None:
        self.log.append("close")

    # the motion's reads
    def read_motion(self) -> tuple[Reading, float]:
        self.log.append("cycle")
        return self._reading(), CYCLE_S


class Motion:
    def __init__(self, robot: FakeRobot):
        self.robot = robot

    def read(self) -> tuple[Reading, float]:
        return self.robot.read_motion()

    def write(self, q: np.ndarray, finished: bool) -> None:
        self.robot.write(q, finished)


class Port:
    """The fake behind the RobotPort protocol (its motion is a Motion)."""

    def __init__(self, robot: FakeRobot):
        self.robot = robot

    def read(self) -> Reading:
        return self.robot.read()

    def start_motion(self) -> Motion:
        self.robot.start_motion()
        return Motion(self.robot)

    def recover(self) -> None:
        self.robot.recover()

    def close(self) -> None:
        self.robot.close()


def started(robots: list[FakeRobot]) -> tuple[ArmLoop, list[Reading]]:
    states: list[Reading] = []
    made = iter(robots)
    loop = ArmLoop(lambda: Port(next(made)), FR3_LIMITS, states.append, lag_limit=0.02)
    loop.start()
    assert loop.connected.wait(WAIT_S)
    return loop, states


def move(by: float = 0.1, duration: float = 0.5):
    goal = HOME.copy()
    goal[0] += by
    return plan(JointTrajectory(samples=[TrajectorySample(t=duration, q=goal.tolist())]), HOME, FR3_LIMITS)


def test_a_reflex_stops_the_motion_says_why_and_is_recovered_from_before_the_next_command():
    log: list[str] = []
    loop, _states = started([FakeRobot(log, fault_at=100)])
    try:
        outcome = loop.run(move()).result(WAIT_S)
        assert not outcome.ok and outcome.stopped and "reflex" in outcome.error and "cartesian_reflex" in outcome.error
        assert "recover" not in log  # not before a command needs it
        assert loop.run(move(by=0.0)).result(WAIT_S).ok
        second = len(log) - 1 - log[::-1].index("start_motion")
        assert log[second - 1] == "recover" and log.count("recover") == 1  # once, just before the command
        assert loop.fault is None
    finally:
        loop.close()


def test_the_contacts_the_robot_senses_in_a_motion_are_in_its_outcome():
    loop, states = started([FakeRobot([], touch_at=200)])
    try:
        outcome = loop.run(move()).result(WAIT_S)
        assert list(outcome.contacts) == ["joint 4"]
        assert any(s.contacts for s in states) and not states[0].contacts  # sensed during the motion
    finally:
        loop.close()


def test_a_robot_lost_mid_motion_fails_the_motion_and_the_loop_reconnects():
    log: list[str] = []
    loop, _states = started([FakeRobot(log, gone_at=50), FakeRobot(log)])
    try:
        with pytest.raises(RobotGone, match="UDP receive"):
            loop.run(move()).result(WAIT_S)
        assert loop.connected.wait(WAIT_S) and "close" in log
        assert loop.run(move()).result(WAIT_S).ok  # on the new connection
    finally:
        loop.close()


def test_state_comes_from_the_control_loop_during_a_motion_and_from_reads_between():
    log: list[str] = []
    loop, states = started([FakeRobot(log)])
    try:
        outcome = loop.run(move(duration=0.3)).result(WAIT_S)
        assert outcome.ok and outcome.contacts == {}
        times = np.array([s.time_s for s in states])
        assert np.all(np.diff(times) > 0) and np.max(np.diff(times)) <= CYCLE_S + 1e-9  # every cycle, no gap
        assert "cycle" in log and log.index("read") < log.index("start_motion")
    finally:
        loop.close()


def test_a_stop_request_ends_the_motion_in_the_loop():
    robot = FakeRobot([])
    loop, _states = started([robot])
    answered: list[bool] = []
    robot.on_cycle = lambda cycle: answered.append(loop.request_stop("a test")) if cycle == 1000 else None
    try:
        outcome = loop.run(move(by=0.3, duration=3.0)).result(WAIT_S)  # asked 1 s into the motion
        assert answered == [True] and outcome.stopped and "a test" in str(outcome.error)
        assert 1.0 < outcome.duration_s < 1.2 and 0.05 < robot.q[0] - HOME[0] < 0.25  # part-way, at rest soon
        assert not loop.request_stop("nothing runs")
    finally:
        loop.close()


def test_holding_needs_the_hands_grasp_and_a_width_within_the_epsilons():
    request = GripperGrasp(width=0.03, epsilon_inner=0.005, epsilon_outer=0.005)
    assert holding(request, True, GripperReading(width=0.028, grasped=True, time_s=0))
    assert not holding(request, True, GripperReading(width=0.02, grasped=True, time_s=0))  # closed past it
    assert not holding(request, False, GripperReading(width=0.03, grasped=True, time_s=0))
    assert not holding(request, True, GripperReading(width=0.03, grasped=False, time_s=0))


class FakeHand:
    def __init__(self, fail: bool = False):
        self.width, self.t, self.fail = 0.08, 0.0, fail

    def read(self) -> GripperReading:
        if self.fail:
            raise GripperFailed("the gripper is gone")
        return GripperReading(width=self.width, grasped=self.width < 0.05, time_s=self.t)

    def move(self, width: float, speed: float) -> bool:
        self.t += abs(self.width - width) / speed
        self.width = width
        return True

    def grasp(self, width: float, speed: float, force: float, inner: float, outer: float) -> bool:
        return self.move(max(width, 0.0), speed)


def test_the_hand_answers_on_its_thread_and_a_lost_hand_is_an_error_then_reconnected():
    hands = iter([FakeHand(fail=True), FakeHand()])
    worker = GripperWorker(lambda: next(hands))
    worker.start()
    try:
        with pytest.raises(GripperFailed):
            worker.move(GripperMove(width=0.04))
        reply = worker.move(GripperMove(width=0.04, speed=0.1))
        assert reply.width == 0.04 and not reply.holding and reply.duration_s == pytest.approx(0.4)
        grasp = worker.grasp(GripperGrasp(width=0.03))
        assert grasp.holding and worker.width == 0.03
    finally:
        worker.close()


def test_the_state_clock_keeps_its_period_and_keeps_increasing_across_a_reconnection():
    clock = StateClock(period_s=0.01)
    sent = [t for raw in np.arange(1, 51) * 0.001 if (t := clock.due(raw)) is not None]
    assert len(sent) == 5
    after = [t for raw in np.arange(1, 31) * 0.001 if (t := clock.due(raw)) is not None]  # the clock restarted
    assert after and after[0] > sent[-1] and np.all(np.diff(after) > 0)


def test_an_incompatible_robot_is_named_with_both_versions_and_what_to_install():
    message = version_error("libfranka: Incompatible library version (server version: 9, library version: 10).")
    assert message is not None and "version 9" in message and "version 10" in message and "install" in message
    assert version_error("libfranka: Connection timeout") is None


def test_a_stop_that_comes_before_its_motion_began_stops_it_as_it_begins():
    loop = ArmLoop(lambda: Port(FakeRobot([])), FR3_LIMITS, lambda _reading: None, lag_limit=0.02)
    running = loop.run(move())  # accepted; the robot thread has not started yet
    assert loop.request_stop("early")
    loop.start()
    try:
        outcome = running.result(WAIT_S)
        assert outcome.stopped and "early" in str(outcome.error) and outcome.duration_s < 0.01
    finally:
        loop.close()


def test_a_robot_that_cannot_be_reached_is_said_once_and_retried_until_it_answers(caplog):
    attempts = iter([ConnectionError("libfranka: Connection timeout")] * 3 + [None])

    def connect() -> Port:
        failure = next(attempts)
        if failure is not None:
            raise failure
        return Port(FakeRobot([]))

    loop = ArmLoop(connect, FR3_LIMITS, lambda _reading: None, lag_limit=0.02)
    with caplog.at_level("ERROR", logger="sonrt.franka"):
        loop.start()
        try:
            assert loop.connected.wait(WAIT_S)
        finally:
            loop.close()
    assert [r.getMessage() for r in caplog.records].count(
        "robot: libfranka: Connection timeout (retrying every 0.5 s)"
    ) == 1
