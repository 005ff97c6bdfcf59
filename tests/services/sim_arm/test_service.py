"""sim_arm as a user runs it: a real process behind `sonrt up sim_arm` (the one the arm's tests share,
tests/cell.py, reset before this module), used over Zenoh."""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import pytest

from schemas.arm import (
    ArmState,
    CameraFrame,
    CaptureRequest,
    ExecuteReply,
    GripperGrasp,
    GripperReply,
    JointTrajectory,
    TrajectorySample,
)
from schemas.keys import Keys
from schemas.sim import FaultReply, LayoutReply, SimDisturb, SimFault, SimReset, SimTruth, SimTruthRequest
from sonrt.bus import RequestFailed, decode, request
from tests.cell import ARM_ONLY

pytestmark = pytest.mark.e2e
KEYS = Keys(ARM_ONLY)


@pytest.fixture(scope="module")
def session(arm_cell):
    arm_cell.reset_cell()
    session = arm_cell.started.session()
    try:
        yield session
    finally:
        session.close()


def test_reset_truth_and_disturb(session) -> None:
    layout = ["G", "B", None, "R", None, None]
    assert request(session, KEYS.sim_reset, SimReset(layout=layout), LayoutReply).layout == layout
    truth = request(session, KEYS.sim_truth, SimTruthRequest(), SimTruth)
    assert truth.layout == layout and {b.color for b in truth.books} == {"R", "G", "B"}
    moved = request(session, KEYS.sim_disturb, SimDisturb(src=3, dst=5), LayoutReply)
    assert moved.layout == ["G", "B", None, None, None, "R"]


def test_bad_requests_get_errors_and_the_service_lives_on(session) -> None:
    request(session, KEYS.sim_reset, SimReset(layout=["R", None, None, None, None, None]), LayoutReply)
    with pytest.raises(RequestFailed, match="slot 4 holds no upright book") as err:
        request(session, KEYS.sim_disturb, SimDisturb(src=4, dst=5), LayoutReply)
    assert err.value.kind == "invalid_request"
    with pytest.raises(RequestFailed, match="no more books of class 'R'"):
        request(session, KEYS.sim_reset, SimReset(layout=["R", "R", None, None, None, None]), LayoutReply)
    with pytest.raises(RequestFailed) as err:  # a payload that is not a GripperGrasp at all
        request(session, KEYS.gripper_grasp, SimDisturb(src=0, dst=1), GripperReply)
    assert err.value.kind == "invalid_request"
    assert request(session, KEYS.sim_truth, SimTruthRequest(), SimTruth).layout[0] == "R"


class StateLog:
    """Arm states as they arrive on the bus."""

    def __init__(self) -> None:
        self.states: list[ArmState] = []
        self._arrived = threading.Condition()

    def __call__(self, sample) -> None:
        with self._arrived:
            self.states.append(ArmState.model_validate_json(sample.payload.to_bytes()))
            self._arrived.notify_all()

    def latest(self, timeout_s: float = 5.0) -> ArmState:
        with self._arrived:
            assert self._arrived.wait_for(lambda: self.states, timeout=timeout_s), "no arm state published"
            return self.states[-1]

    def wait_for(self, shows: Callable[[ArmState], bool], what: str, timeout_s: float = 30.0) -> None:
        with self._arrived:
            assert self._arrived.wait_for(lambda: self.states and shows(self.states[-1]), timeout=timeout_s), what


def test_state_is_published_at_50_hz_of_sim_time_while_executing(session) -> None:
    request(session, KEYS.sim_reset, SimReset(seed=1), LayoutReply)
    log = StateLog()
    subscriber = session.declare_subscriber(KEYS.arm_state, log)
    try:
        start = np.array(log.latest().q)
        begun = log.latest().sim_time
        goal = start + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        traj = JointTrajectory(samples=[TrajectorySample(t=1.0, q=goal.tolist())])
        reply = request(session, KEYS.arm_execute, traj, ExecuteReply, timeout_s=30.0)
        assert reply.ok and reply.final_q[0] == pytest.approx(goal[0], abs=2e-3)
        bad = JointTrajectory(samples=[TrajectorySample(t=0.01, q=(goal + 1.0).tolist())])
        rejected = request(session, KEYS.arm_execute, bad, ExecuteReply)
        assert not rejected.ok and "over its limit" in rejected.error
        ended = log.latest().sim_time
    finally:
        subscriber.undeclare()
    times = [s.sim_time for s in log.states if begun <= s.sim_time <= ended]
    # Published every 10 ms of sim time; the bus may drop a sample under load (its default congestion
    # control), so the promise checked is the rate that arrives, not every single gap.
    assert ended - begun >= 1.0 - 1e-6 and len(times) >= 50 * (ended - begun)  # the 1 s trajectory, to float error
    assert np.median(np.diff(times)) == pytest.approx(0.01, abs=1e-6)


def test_a_refused_trajectory_never_makes_the_arm_busy_for_a_valid_one(session) -> None:
    """The contract's checks come before the arm is taken: a trajectory outside the limits, or one that starts
    away from the arm, sent while another runs, gets its own refusal; one that is valid gets "busy"."""
    request(session, KEYS.sim_reset, SimReset(seed=1), LayoutReply)
    log = StateLog()
    subscriber = session.declare_subscriber(KEYS.arm_state, log)
    try:
        start = np.array(log.latest().q)
        goal = start + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.6])
        long = JointTrajectory(samples=[TrajectorySample(t=6.0, q=goal.tolist())])
        replies: list[ExecuteReply] = []
        running = threading.Thread(
            target=lambda: replies.append(request(session, KEYS.arm_execute, long, ExecuteReply, timeout_s=60.0))
        )
        running.start()
        log.wait_for(lambda state: abs(state.q[6] - start[6]) > 0.01, "the arm under way")
        outside = JointTrajectory(samples=[TrajectorySample(t=1.0, q=(start + 10.0).tolist())])
        refused = request(session, KEYS.arm_execute, outside, ExecuteReply)
        assert not refused.ok and "outside its limits" in refused.error
        far = JointTrajectory(samples=[TrajectorySample(t=0.0, q=(start + [0.3, 0, 0, 0, 0, 0, 0]).tolist())])
        refused = request(session, KEYS.arm_execute, far, ExecuteReply)
        assert not refused.ok and "from the arm's position" in refused.error
        with pytest.raises(RequestFailed) as busy:
            request(
                session,
                KEYS.arm_execute,
                JointTrajectory(samples=[TrajectorySample(t=1.0, q=start.tolist())]),
                ExecuteReply,
            )
        assert busy.value.kind == "busy"
        running.join(timeout=60.0)
        assert replies and replies[0].ok, replies
    finally:
        subscriber.undeclare()


def test_grasp_capture_and_fault(session) -> None:
    request(session, KEYS.sim_reset, SimReset(layout=[None] * 6), LayoutReply)
    grasp = request(session, KEYS.gripper_grasp, GripperGrasp(width=0.03), GripperReply)
    assert not grasp.holding and grasp.width < 0.002
    streamed: list[bytes] = []
    got_frame = threading.Event()
    subscriber = session.declare_subscriber(
        KEYS.camera_frames, lambda sample: (streamed.append(sample.payload.to_bytes()), got_frame.set())
    )
    try:
        frame = request(session, KEYS.camera_capture, CaptureRequest(), CameraFrame, timeout_s=10.0)
        assert got_frame.wait(10), "the capture was not streamed on camera/frames"
    finally:
        subscriber.undeclare()
    assert len(frame.depth) == 4 * frame.intrinsics.width * frame.intrinsics.height
    assert decode(streamed[0], "application/msgpack", CameraFrame) == frame
    faults = request(session, KEYS.sim_fault, SimFault(slip_next_grasp=True, depth_noise=0.003), FaultReply)
    assert faults.slip_next_grasp and faults.depth_noise == 0.003


def test_stops_cleanly_after_rendering(router_endpoint) -> None:
    """SIGTERM after a capture: the renderer is released on the thread that owns its GL context, exit 0."""
    import signal

    from sonrt.bus import open_session, wait_for_services
    from tests.conftest import Launched

    keys = Keys("simstop")
    service = Launched(["run", "sim_arm"], env={"SONRT_ZENOH_CONNECT": router_endpoint, "SONRT_CELL": "simstop"})
    client = open_session(connect=[router_endpoint])
    try:
        assert wait_for_services(client, keys, {"arm", "camera", "sim"}, timeout_s=120) == set()
        request(client, keys.camera_capture, CaptureRequest(), CameraFrame, timeout_s=30.0)
        service.process.send_signal(signal.SIGTERM)
        assert service.process.wait(timeout=10) == 0
    finally:
        client.close()
        service.stop()
