"""The Franka driver on the bus: the arm contract (docs/arm-contract.md) through pylibfranka.

The robot thread (services/franka/loop.py) owns the robot: it reads the state between motions and runs
the 1 kHz joint position loop during them, publishing `arm_state` from both. `execute` is checked here,
against the arm's limits and where it is, before libfranka sees anything (services/franka/follower.py);
a second one while one runs is refused (busy). `stop`, and the watchdog when motion's liveliness token
goes, ramp the arm to rest in the loop. The hand runs on a thread of its own (services/franka/gripper.py).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import TimeoutError as FutureTimeout
from typing import TypeVar

import numpy as np

from schemas import endpoints
from schemas.arm import ArmState, ExecuteReply, GripperGrasp, GripperMove, GripperReply, JointTrajectory
from schemas.common import StopReply
from schemas.interface import Role
from schemas.settings import FrankaSettings
from services.franka.follower import Refused, plan
from services.franka.gripper import GripperFailed, GripperWorker
from services.franka.loop import ArmLoop, Reading, RobotGone
from sonrt.bus import Liveliness, ServiceError
from sonrt.robot_model import FR3_LIMITS, PANDA_LIMITS

STATE_PERIOD_S = 0.01  # controller time between arm state messages (100 Hz, above the 50 Hz promised)
COMMANDER = Role.MOTION  # the watchdog stops the arm when this role's token goes
CONNECT_WAIT_S = 10.0  # setup waits this long for the first state (a driver without one serves nothing)
REPLY_MARGIN_S = 20.0  # beyond twice a plan's duration, the longest an execute waits on the robot thread
R = TypeVar("R", GripperMove, GripperGrasp)


class StateClock:
    """Which readings become `arm_state` (one per STATE_PERIOD_S of the controller's clock) and their time:
    the controller's clock, kept increasing across a reconnection (the robot restarts it)."""

    def __init__(self, period_s: float = STATE_PERIOD_S):
        self.period_s = period_s
        self._last_raw: float | None = None
        self._offset = 0.0
        self._last_sent = -np.inf

    def due(self, raw: float) -> float | None:
        """The time to publish a reading taken at `raw` under, or None when it is not due."""
        if self._last_raw is not None and raw < self._last_raw:  # a new connection: its clock from zero
            self._offset += self._last_raw - raw + 0.001
        self._last_raw = raw
        t = raw + self._offset
        if t - self._last_sent < self.period_s - 1e-9:
            return None
        self._last_sent = t
        return t


def setup(node) -> Callable[[], None]:
    settings = FrankaSettings()
    from services.franka.robot import FrankaHand, FrankaRobot  # pylibfranka: only in the driver's process

    limits = FR3_LIMITS if settings.arm == "fr3" else PANDA_LIMITS
    publisher = node.publisher(endpoints.arm_state)
    hand = GripperWorker(lambda: FrankaHand(settings.host))
    clock = StateClock()

    def on_state(reading: Reading) -> None:
        t = clock.due(reading.time_s)
        if t is not None:
            publisher.put(ArmState(q=reading.q.tolist(), dq=reading.dq.tolist(), gripper_width=hand.width, sim_time=t))

    loop = ArmLoop(lambda: FrankaRobot(settings.host, settings.realtime), limits, on_state, settings.lag_limit_rad)
    hand.start()
    loop.start()
    if not loop.connected.wait(CONNECT_WAIT_S):
        node.log.error(
            "no robot at %s yet: the driver keeps trying (execute answers unavailable meanwhile)", settings.host
        )
    executing = threading.Lock()

    def execute(trajectory: JointTrajectory) -> ExecuteReply:
        if not executing.acquire(blocking=False):
            raise ServiceError("busy", "a trajectory is running: stop it first, or wait for its reply")
        try:
            return run(trajectory)
        finally:
            executing.release()

    def run(trajectory: JointTrajectory) -> ExecuteReply:
        latest = loop.latest
        if latest is None:
            raise ServiceError("unavailable", f"the robot at {settings.host} is not connected (yet): try again")
        q_now = latest.q

        def reply(ok: bool, error: str | None, duration: float = 0.0, tracking: float = 0.0, stopped=False):
            now = loop.latest.q if loop.latest is not None else q_now
            return ExecuteReply(
                ok=ok,
                duration_s=duration,
                max_tracking_error=tracking,
                final_q=now.tolist(),
                stopped=stopped,
                error=error,
            )

        try:
            checked = plan(trajectory, q_now, limits)
        except Refused as exc:
            return reply(False, str(exc))
        try:
            outcome = loop.run(checked).result(timeout=2 * checked.duration_s + REPLY_MARGIN_S)
        except RobotGone as exc:
            raise ServiceError("unavailable", f"{exc}; the driver reconnects") from exc
        except FutureTimeout as exc:
            raise ServiceError("unavailable", "the robot thread did not finish the trajectory in time") from exc
        return reply(outcome.ok, outcome.error, outcome.duration_s, outcome.max_tracking_error, outcome.stopped)

    node.serve(endpoints.arm_execute, execute, workers=2)  # the second answers "busy"
    node.serve(endpoints.arm_stop, lambda r: StopReply(stopping=loop.request_stop(r.reason)))

    def on_gone(name: str) -> None:
        if name == COMMANDER:
            stopped = loop.request_stop(f"{COMMANDER} is gone (watchdog)")
            node.log.warning("watchdog: %s is gone: %s", COMMANDER, "stopping" if stopped else "nothing runs; holding")

    watchdog = Liveliness.of_cell(node.session, node.keys, on_gone=on_gone)

    def on_hand(work: Callable[[R], GripperReply]) -> Callable[[R], GripperReply]:
        def handler(request: R) -> GripperReply:
            try:
                return work(request)
            except GripperFailed as exc:
                raise ServiceError("unavailable", str(exc)) from exc

        return handler

    node.serve(endpoints.gripper_move, on_hand(hand.move))
    node.serve(endpoints.gripper_grasp, on_hand(hand.grasp))

    def cleanup() -> None:
        watchdog.close()
        loop.request_stop("the driver stops")
        loop.close()
        hand.close()

    return cleanup
