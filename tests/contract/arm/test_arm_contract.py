"""Conformance of an arm driver to docs/arm-contract.md. Every motion is small and slow, from wherever
the arm is: the suite is meant to be run against a real Franka driver as well as against sim_arm
(`--arm-cell`, `--arm-connect`: tests/contract/conftest.py)."""

from __future__ import annotations

import json
import re
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import get_args

import numpy as np
import pytest
import zenoh

from schemas import endpoints
from schemas.arm import (
    SETTLE_MAX_S,
    SETTLED_RAD,
    ArmModelQuery,
    ArmState,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    JointTrajectory,
    TrajectorySample,
)
from schemas.common import ErrorReply, StopRequest
from schemas.config import Robot
from schemas.interface import Query, Role
from services.motion.trajectory import Limits, joint_motion
from sonrt.bus import JSON, RequestFailed, ServiceNode, decode
from sonrt.robot_description import model_mismatch
from sonrt.robot_model import Q_MAX, Q_MIN, V_MAX

pytestmark = pytest.mark.e2e

WAIT_S = 30.0
SMALL_RAD = 0.08  # the largest joint motion the suite commands
SLOW = 0.2  # of the joint limits
# A trajectory a test stops part-way (a stop, the watchdog): about 7 s, so that it still runs when a loaded
# machine delivers the arm's first moving states and the test's next request late (at 0.05 of the limits it
# lasted under 2 s, and a second trajectory once arrived after it ended, so was not refused as busy).
CREEP = 0.01  # of the joint limits
KEPT = 2000  # states kept (2 s of a Franka's 1 kHz)
HOLD_S = 0.2  # of the arm's clock: how long states must show it holding a position


class Arm:
    """The arm's endpoints on one node, and its state as it streams."""

    def __init__(self, node: ServiceNode):
        self.node = node
        self.states: deque[ArmState] = deque(maxlen=KEPT)
        self.received = 0  # states received so far (more than are kept)
        self.changed = threading.Condition()
        node.subscribe(endpoints.arm_state, self._on_state)

    def _on_state(self, state: ArmState) -> None:
        with self.changed:
            self.states.append(state)
            self.received += 1
            self.changed.notify_all()

    def since(self, received: int) -> list[ArmState]:
        """The states received after the first `received` (the caller holds `changed`)."""
        newer = self.received - received
        assert newer <= len(self.states), f"{newer} states arrived while the test looked away; {KEPT} are kept"
        return list(self.states)[len(self.states) - newer :]

    def wait(self, condition, what: str, timeout_s: float = WAIT_S) -> None:
        with self.changed:
            assert self.changed.wait_for(condition, timeout_s), what

    def state(self) -> ArmState:
        """A state received after this call."""
        with self.changed:
            seen = self.received
            assert self.changed.wait_for(lambda: self.received > seen, WAIT_S), "a fresh arm state"
            return self.states[-1]

    def holds(self, at: Callable[[ArmState], bool], what: str) -> ArmState:
        """The first state from now on that satisfies `at`, once those of the HOLD_S after it do too:
        where the arm is, and stays. (States published before a reply may arrive after it: the state
        and the reply travel apart.)"""
        with self.changed:
            seen = self.received

            def held() -> bool:
                states = self.since(seen)
                first = next((i for i, s in enumerate(states) if at(s)), None)
                return first is not None and states[-1].sim_time >= states[first].sim_time + HOLD_S

            assert self.changed.wait_for(held, WAIT_S), f"no state {what} within {WAIT_S:g} s"
            states = self.since(seen)
            first = next(i for i, s in enumerate(states) if at(s))
            after = [s for s in states[first:] if not at(s)]
            assert not after, f"the arm did not hold {what}: {after[0]}"
            return states[first]

    def q(self) -> np.ndarray:
        return np.array(self.state().q)

    def execute(self, trajectory: JointTrajectory) -> ExecuteReply:
        """The commander's timeout: twice the trajectory's duration plus 20 s."""
        return self.node.ask(endpoints.arm_execute, trajectory, timeout_s=2 * trajectory.samples[-1].t + 20)

    def raw_request(self, endpoint: Query, payload: bytes, encoding: str | None = None) -> list[zenoh.Reply]:
        """The replies to a request sent as bytes, past the models' checks (what a faulty client sends)."""
        return list(self.node.session.get(self.node.keys.of(endpoint), payload=payload, encoding=encoding, timeout=10))


@pytest.fixture(scope="module")
def arm(arm_node):
    arm = Arm(arm_node)
    arm.state()  # the stream is up
    return arm


def small_motion(q: np.ndarray, amplitude: float = SMALL_RAD, speed: float = SLOW) -> JointTrajectory:
    """There and back on the joint with the most room, within the limits, from `q`."""
    room = np.minimum(q - Q_MIN, Q_MAX - q)
    joint = int(np.argmax(room))
    away = q.copy()
    away[joint] += amplitude if Q_MAX[joint] - q[joint] > q[joint] - Q_MIN[joint] else -amplitude
    return joint_motion([q, away, q], Limits.official(speed)).to_message()


def test_state_streams_at_50_hz_or_more_within_the_limits(arm):
    with arm.changed:
        start = arm.received
    arm.wait(lambda: arm.received >= start + 60, "60 arm states")
    with arm.changed:
        states = arm.since(start)[:60]
    times = np.array([s.sim_time for s in states])
    assert np.all(np.diff(times) > 0) and np.max(np.diff(times)) <= 0.02 + 1e-9, np.diff(times).max()
    for s in states:
        assert len(s.q) == len(s.dq) == 7
        assert np.all(np.array(s.q) >= Q_MIN - 1e-3) and np.all(np.array(s.q) <= Q_MAX + 1e-3)
        assert 0.0 <= s.gripper_width <= 0.08 + 1e-3


def test_the_arm_serves_the_model_of_a_franka_arm(arm):
    """Its robot's (a driver's, as the robot gave it at connect) or the simulated one: motion and the recorder
    check it against the cell config's robot."""
    served = arm.node.ask(endpoints.arm_model, ArmModelQuery())
    assert served.source in ("robot", "simulator")
    verdicts = {robot: model_mismatch(served.urdf, robot) for robot in get_args(Robot)}
    assert None in verdicts.values(), verdicts


def test_a_small_trajectory_runs_and_the_reply_says_where_the_arm_ended(arm):
    start = arm.q()
    trajectory = small_motion(start)
    reply = arm.execute(trajectory)
    assert reply.ok and not reply.stopped and reply.error is None
    assert reply.duration_s >= trajectory.samples[-1].t - 1e-6
    assert np.max(np.abs(np.array(reply.final_q) - trajectory.samples[-1].q)) < 0.01
    arm.holds(lambda s: np.max(np.abs(np.array(s.q) - start)) < 0.01, "back where it started")


def test_the_reply_comes_once_the_arm_has_settled_and_no_later_than_the_settle_limit(arm):
    """Settled: each joint within SETTLED_RAD of the last sample (and slower than SETTLED_SPEED); the
    driver waits for it SETTLE_MAX_S at most, and the wait is robot time in `duration_s`."""
    trajectory = small_motion(arm.q())
    end = trajectory.samples[-1]
    reply = arm.execute(trajectory)
    assert reply.ok, reply.error
    assert np.max(np.abs(np.array(reply.final_q) - end.q)) <= SETTLED_RAD + 1e-6, "settled on the last sample"
    assert end.t - 1e-6 <= reply.duration_s <= end.t + SETTLE_MAX_S + 0.01, "no longer than the settle limit"


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda q: [TrajectorySample(t=0.0, q=(q + 0.2).tolist())], "starts .* from the arm's position"),
        (
            lambda q: [TrajectorySample(t=0.5, q=np.where(np.arange(7) == 3, Q_MAX[3] + 0.1, q).tolist())],
            "outside its limits",
        ),
        (
            lambda q: [
                TrajectorySample(t=0.0, q=q.tolist()),
                TrajectorySample(t=0.01, q=(q + np.where(np.arange(7) == 0, 0.1, 0)).tolist()),
            ],
            "over its limit",
        ),
        (lambda q: [TrajectorySample(t=0.5, q=q.tolist(), dq=(V_MAX * 2).tolist())], "exceeds its limit"),
    ],
    ids=["far-from-the-arm", "outside-the-limits", "too-fast-between-samples", "too-fast-sample-velocity"],
)
def test_a_trajectory_the_driver_must_refuse_is_refused_and_the_arm_does_not_move(arm, make, words):
    before = arm.q()
    reply = arm.execute(JointTrajectory(samples=make(before)))
    assert not reply.ok and not reply.stopped
    assert reply.error is not None and re.search(words, reply.error), reply.error
    assert np.max(np.abs(arm.q() - before)) < 1e-3


def test_non_finite_values_are_refused(arm):
    before = arm.q()
    payload = json.dumps({"samples": [{"t": 0.5, "q": [float("nan")] + before[1:].tolist()}]}).encode()
    replies = arm.raw_request(endpoints.arm_execute, payload, JSON)
    assert len(replies) == 1, replies
    reply = replies[0]
    if reply.ok is not None:  # the schema let it through: the driver itself refuses it
        answer = decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding), ExecuteReply)
        assert not answer.ok and answer.error is not None and "non-finite" in answer.error
    else:
        assert decode(reply.err.payload.to_bytes(), str(reply.err.encoding), ErrorReply).kind == "invalid_request"
    assert np.max(np.abs(arm.q() - before)) < 1e-3


def test_a_malformed_request_gets_an_error_reply_and_the_driver_keeps_serving(arm):
    replies = arm.raw_request(endpoints.arm_execute, b'{"samples": "none"}')
    assert len(replies) == 1 and replies[0].err is not None, replies
    assert decode(replies[0].err.payload.to_bytes(), str(replies[0].err.encoding), ErrorReply).kind == "invalid_request"
    assert arm.node.ask(endpoints.arm_stop, StopRequest(), timeout_s=5).stopping is False  # still serving


def run_in_background(arm: Arm, trajectory: JointTrajectory) -> Future:
    pool = ThreadPoolExecutor(max_workers=1)
    future = pool.submit(arm.execute, trajectory)
    pool.shutdown(wait=False)
    start = np.array(trajectory.samples[0].q)
    arm.wait(lambda: np.max(np.abs(np.array(arm.states[-1].q) - start)) > 0.005, "the arm moving")
    return future


def test_stop_ends_the_trajectory_where_the_arm_is_and_is_answered_at_once(arm):
    assert arm.node.ask(endpoints.arm_stop, StopRequest(reason="nothing runs"), timeout_s=5).stopping is False
    start = arm.q()
    running = run_in_background(arm, small_motion(start, speed=CREEP))
    with pytest.raises(RequestFailed, match="busy"):  # one trajectory at a time
        arm.execute(small_motion(start))
    assert arm.node.ask(endpoints.arm_stop, StopRequest(reason="contract test")).stopping  # the table's 2 s
    reply = running.result(WAIT_S)
    assert not reply.ok and reply.stopped and "contract test" in reply.error
    held = np.array(reply.final_q)
    later = np.array(arm.holds(lambda s: np.max(np.abs(np.array(s.q) - held)) < 0.005, "where it stopped").q)
    assert np.max(np.abs(held - start)) > 0.005  # part-way, not at either end
    back = JointTrajectory(
        samples=[TrajectorySample(t=0.0, q=later.tolist()), TrajectorySample(t=2.0, q=start.tolist())]
    )
    assert arm.execute(back).ok


def test_the_watchdog_stops_the_arm_when_its_commander_goes(arm):
    token = arm.node.session.liveliness().declare_token(arm.node.keys.alive(Role.MOTION))
    try:
        start = arm.q()
        running = run_in_background(arm, small_motion(start, speed=CREEP))
    finally:
        token.undeclare()  # the commander "dies" mid-trajectory
    reply = running.result(WAIT_S)
    assert reply.stopped and "watchdog" in reply.error
    now = arm.q()
    assert arm.execute(
        JointTrajectory(samples=[TrajectorySample(t=0.0, q=now.tolist()), TrajectorySample(t=2.0, q=start.tolist())])
    ).ok


def test_the_gripper_moves_to_a_width_and_a_grasp_on_nothing_holds_nothing(arm):
    half = arm.node.ask(endpoints.gripper_move, GripperMove(width=0.04))
    assert abs(half.width - 0.04) < 0.002 and not half.holding
    empty = arm.node.ask(endpoints.gripper_grasp, GripperGrasp(width=0.035, force=20.0))
    assert not empty.holding and empty.width < 0.005
    opened = arm.node.ask(endpoints.gripper_move, GripperMove(width=0.08))
    assert abs(opened.width - 0.08) < 0.002
    # the reply says how long the fingers took: no less than the travel at the requested speed
    assert opened.duration_s >= (opened.width - empty.width) / GripperMove(width=0.08).speed - 0.01
    # and the state says so from the reply's time on (the arm's clock: sim_time)
    arm.holds(lambda s: s.sim_time >= opened.sim_time, "after the reply")
    with arm.changed:
        after = [s for s in arm.states if s.sim_time >= opened.sim_time]
    assert after and all(abs(s.gripper_width - 0.08) < 0.002 for s in after), [s.gripper_width for s in after]
