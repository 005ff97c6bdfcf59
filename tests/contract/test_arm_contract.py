"""Conformance of an arm driver to docs/arm-contract.md. Every motion is small and slow, from wherever
the arm is: the suite is meant to be run against a real Franka driver as well as against sim_arm."""

from __future__ import annotations

import json
import re
import threading
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pytest

from schemas.arm import (
    ArmState,
    CameraFrame,
    CaptureRequest,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    GripperReply,
    JointTrajectory,
    TrajectorySample,
)
from schemas.common import ErrorReply, StopReply, StopRequest
from services.motion.trajectory import Limits, joint_motion
from sonrt.bus import JSON, RequestFailed, decode
from sonrt.robot_model import Q_MAX, Q_MIN, V_MAX

pytestmark = pytest.mark.e2e

WAIT_S = 30.0
SMALL_RAD = 0.08  # the largest joint motion the suite commands
SLOW = 0.2  # of the joint limits


class Arm:
    """The contract's keys, and the arm's state as it streams."""

    def __init__(self, node):
        self.node, self.keys = node, node.keys
        self.states: list[ArmState] = []
        self.frames: list[CameraFrame] = []
        self.changed = threading.Condition()
        node.subscribe(self.keys.arm_state, ArmState, self._on_state)
        node.subscribe(self.keys.camera_frames, CameraFrame, self._on_frame)

    def _on_state(self, state: ArmState) -> None:
        with self.changed:
            self.states.append(state)
            del self.states[:-2000]
            self.changed.notify_all()

    def _on_frame(self, frame: CameraFrame) -> None:
        with self.changed:
            self.frames.append(frame)
            self.changed.notify_all()

    def wait(self, condition, what: str, timeout_s: float = WAIT_S) -> None:
        with self.changed:
            assert self.changed.wait_for(condition, timeout_s), what

    def state(self) -> ArmState:
        with self.changed:
            seen = len(self.states)
        self.wait(lambda: len(self.states) > seen, "a fresh arm state")
        return self.states[-1]

    def q(self) -> np.ndarray:
        return np.array(self.state().q)

    def execute(self, trajectory: JointTrajectory) -> ExecuteReply:
        return self.node.request(self.keys.arm_execute, trajectory, ExecuteReply, 2 * trajectory.samples[-1].t + 20)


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
        start = len(arm.states)
    arm.wait(lambda: len(arm.states) >= start + 60, "60 arm states")
    states = arm.states[start : start + 60]
    times = np.array([s.sim_time for s in states])
    assert np.all(np.diff(times) > 0) and np.max(np.diff(times)) <= 0.02 + 1e-9, np.diff(times).max()
    for s in states:
        assert len(s.q) == len(s.dq) == 7
        assert np.all(np.array(s.q) >= Q_MIN - 1e-3) and np.all(np.array(s.q) <= Q_MAX + 1e-3)
        assert 0.0 <= s.gripper_width <= 0.08 + 1e-3


def test_a_small_trajectory_runs_and_the_reply_says_where_the_arm_ended(arm):
    start = arm.q()
    trajectory = small_motion(start)
    reply = arm.execute(trajectory)
    assert reply.ok and not reply.stopped and reply.error is None
    assert reply.duration_s >= trajectory.samples[-1].t - 1e-6
    assert np.max(np.abs(np.array(reply.final_q) - trajectory.samples[-1].q)) < 0.01
    assert np.max(np.abs(arm.q() - start)) < 0.01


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
    replies = list(arm.node.session.get(arm.keys.arm_execute, payload=payload, encoding=JSON, timeout=10))
    reply = replies[0]
    if reply.ok is not None:  # the schema let it through: the driver itself refuses it
        answer = decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding), ExecuteReply)
        assert not answer.ok and "non-finite" in answer.error
    else:
        assert decode(reply.err.payload.to_bytes(), str(reply.err.encoding), ErrorReply).kind == "invalid_request"
    assert np.max(np.abs(arm.q() - before)) < 1e-3


def test_a_malformed_request_gets_an_error_reply_and_the_driver_keeps_serving(arm):
    replies = list(arm.node.session.get(arm.keys.arm_execute, payload=b'{"samples": "none"}', timeout=10))
    assert replies[0].err is not None
    assert decode(replies[0].err.payload.to_bytes(), str(replies[0].err.encoding), ErrorReply).kind == "invalid_request"
    assert arm.node.request(arm.keys.arm_stop, StopRequest(), StopReply, 5).stopping is False  # still serving


def run_in_background(arm: Arm, trajectory: JointTrajectory) -> Future:
    pool = ThreadPoolExecutor(max_workers=1)
    future = pool.submit(arm.execute, trajectory)
    pool.shutdown(wait=False)
    start = np.array(trajectory.samples[0].q)
    arm.wait(lambda: np.max(np.abs(np.array(arm.states[-1].q) - start)) > 0.005, "the arm moving")
    return future


def test_stop_ends_the_trajectory_where_the_arm_is_and_is_answered_at_once(arm):
    assert arm.node.request(arm.keys.arm_stop, StopRequest(reason="nothing runs"), StopReply, 5).stopping is False
    start = arm.q()
    running = run_in_background(arm, small_motion(start, speed=0.05))
    with pytest.raises(RequestFailed, match="busy"):  # one trajectory at a time
        arm.execute(small_motion(start))
    assert arm.node.request(arm.keys.arm_stop, StopRequest(reason="contract test"), StopReply, 2).stopping
    reply = running.result(WAIT_S)
    assert not reply.ok and reply.stopped and "contract test" in reply.error
    held = np.array(reply.final_q)
    later = arm.q()
    assert np.max(np.abs(later - held)) < 0.005  # it holds where it stopped
    assert np.max(np.abs(held - start)) > 0.005  # part-way, not at either end
    back = JointTrajectory(
        samples=[TrajectorySample(t=0.0, q=later.tolist()), TrajectorySample(t=2.0, q=start.tolist())]
    )
    assert arm.execute(back).ok


def test_the_watchdog_stops_the_arm_when_its_commander_goes(arm):
    token = arm.node.session.liveliness().declare_token(arm.keys.alive("motion"))
    try:
        start = arm.q()
        running = run_in_background(arm, small_motion(start, speed=0.05))
    finally:
        token.undeclare()  # the commander "dies" mid-trajectory
    reply = running.result(WAIT_S)
    assert reply.stopped and "watchdog" in reply.error
    now = arm.q()
    assert arm.execute(
        JointTrajectory(samples=[TrajectorySample(t=0.0, q=now.tolist()), TrajectorySample(t=2.0, q=start.tolist())])
    ).ok


def test_the_gripper_moves_to_a_width_and_a_grasp_on_nothing_holds_nothing(arm):
    half = arm.node.request(arm.keys.gripper_move, GripperMove(width=0.04), GripperReply, 20)
    assert abs(half.width - 0.04) < 0.002 and not half.holding
    empty = arm.node.request(arm.keys.gripper_grasp, GripperGrasp(width=0.035, force=20.0), GripperReply, 20)
    assert not empty.holding and empty.width < 0.005
    opened = arm.node.request(arm.keys.gripper_move, GripperMove(width=0.08), GripperReply, 20)
    assert abs(opened.width - 0.08) < 0.002
    # the reply says how long the fingers took: no less than the travel at the requested speed
    assert opened.duration_s >= (opened.width - empty.width) / GripperMove(width=0.08).speed - 0.01
    assert abs(arm.state().gripper_width - 0.08) < 0.002


def test_a_capture_carries_its_joint_state_and_is_streamed(arm):
    q = arm.q()
    frame = arm.node.request(arm.keys.camera_capture, CaptureRequest(depth=True), CameraFrame, 10)
    k = frame.intrinsics
    assert (k.width, k.height) == (640, 480) and len(frame.rgb) == 3 * 640 * 480 and len(frame.depth) == 4 * 640 * 480
    assert np.max(np.abs(np.array(frame.q) - q)) < 0.005
    arm.wait(lambda: any(f.frame_id == frame.frame_id for f in arm.frames), "the frame on camera/frames")
    assert arm.node.request(arm.keys.camera_capture, CaptureRequest(depth=False), CameraFrame, 10).depth is None
