"""The Franka driver on the bus: the arm contract (docs/arm-contract.md) through pylibfranka.

The robot thread (services/franka/loop.py) owns the robot: it reads the state between motions and runs
the 1 kHz joint position loop during them, publishing `arm_state` from both. `execute` is checked here,
against the arm's limits and where it is, before libfranka sees anything (services/franka/follower.py);
a second one while one runs is refused (busy). `stop`, and the watchdog when motion's liveliness token
goes, ramp the arm to rest in the loop. The hand runs on a thread of its own (services/franka/gripper.py).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import TimeoutError as FutureTimeout
from typing import TypeVar

import numpy as np

from schemas import endpoints
from schemas.arm import (
    ArmModel,
    ArmModelQuery,
    ArmState,
    Contact,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    GripperReply,
    JointTrajectory,
)
from schemas.common import StopReply, StopRequest
from schemas.interface import Role
from schemas.settings import FrankaSettings
from services.franka.follower import Outcome, Refused, plan
from services.franka.gripper import GripperFailed, GripperWorker
from services.franka.loop import ArmLoop, Reading, RobotGone
from sonrt.bus import Liveliness, Publisher, ServiceError
from sonrt.config import load_cell_config
from sonrt.robot_model import FR3_LIMITS, JointLimits

COMMANDER = Role.MOTION  # the watchdog stops the arm when this role's token goes
CONNECT_WAIT_S = 10.0  # setup waits this long for the first state (a driver without one serves nothing)
REPLY_MARGIN_S = 20.0  # beyond twice a plan's duration, the longest an execute waits on the robot thread
R = TypeVar("R", GripperMove, GripperGrasp)
UNKNOWN_OTHER = "unknown (the robot senses a contact, not what it touches)"


class StateClock:
    """Which readings become `arm_state` (one per `period_s` of the controller's clock) and their time:
    the controller's clock, kept increasing across a reconnection (the robot restarts it)."""

    def __init__(self, period_s: float):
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


class FrankaArm:
    """The driver's handlers over its robot thread and its hand."""

    def __init__(
        self, settings: FrankaSettings, limits: JointLimits, publisher: Publisher[ArmState], log: logging.Logger
    ):
        from services.franka.robot import FrankaHand, FrankaRobot  # pylibfranka: only in the driver's process

        self.settings, self.log, self._publisher = settings, log, publisher
        self.limits = limits
        self.hand = GripperWorker(lambda: FrankaHand(settings.host))
        self._clock = StateClock(1.0 / settings.state_rate_hz)
        self._model: ArmModel | None = None  # the robot's, as it gave it at the latest connect

        def connect() -> FrankaRobot:
            robot = FrankaRobot(settings.host, settings.realtime)
            self._model = ArmModel(urdf=robot.model_urdf, source="robot")
            return robot

        self.loop = ArmLoop(connect, self.limits, self._on_state, settings.lag_limit_rad)
        self._executing = threading.Lock()

    def start(self) -> None:
        self.hand.start()
        self.loop.start()
        if not self.loop.connected.wait(CONNECT_WAIT_S):
            self.log.error("no robot at %s yet: the driver keeps trying (execute: unavailable)", self.settings.host)

    def _on_state(self, reading: Reading) -> None:
        t = self._clock.due(reading.time_s)
        if t is not None:
            q, dq, width = reading.q.tolist(), reading.dq.tolist(), self.hand.width
            # The host's time as the reading arrives (the 1 kHz exchange: under a millisecond on the direct
            # link), each time: a least over a window would fall behind a clock that runs at another rate
            # (franky-sim's, at 0.3 to 0.7 of real time here).
            offset = time.time() - t
            self._publisher.put(ArmState(q=q, dq=dq, gripper_width=width, sim_time=t, host_offset=offset))

    def execute(self, trajectory: JointTrajectory) -> ExecuteReply:
        if not self._executing.acquire(blocking=False):
            raise ServiceError("busy", "a trajectory is running: stop it first, or wait for its reply")
        try:
            return self._run(trajectory)
        finally:
            self._executing.release()

    def _reply(self, ok: bool, error: str | None, outcome: Outcome | None = None) -> ExecuteReply:
        latest = self.loop.latest
        final = latest.q.tolist() if latest is not None else [0.0] * 7
        if outcome is None:
            return ExecuteReply(ok=ok, duration_s=0.0, max_tracking_error=0.0, final_q=final, error=error)
        contacts = [Contact(robot_part=part, other=UNKNOWN_OTHER, sim_time=t) for part, t in outcome.contacts.items()]
        if contacts and error is not None:
            error += "; touching: " + ", ".join(outcome.contacts)
        return ExecuteReply(
            ok=ok,
            duration_s=outcome.duration_s,
            max_tracking_error=outcome.max_tracking_error,
            final_q=final,
            contacts=contacts,
            stopped=outcome.stopped,
            error=error,
        )

    def _run(self, trajectory: JointTrajectory) -> ExecuteReply:
        latest = self.loop.latest
        if latest is None:
            raise ServiceError("unavailable", f"the robot at {self.settings.host} is not connected (yet): try again")
        try:
            checked = plan(trajectory, latest.q, self.limits)
        except Refused as exc:
            return self._reply(False, str(exc))
        try:
            outcome = self.loop.run(checked).result(timeout=2 * checked.duration_s + REPLY_MARGIN_S)
        except RobotGone as exc:
            raise ServiceError("unavailable", f"{exc}; the driver reconnects") from exc
        except FutureTimeout as exc:
            raise ServiceError("unavailable", "the robot thread did not finish the trajectory in time") from exc
        return self._reply(outcome.ok, outcome.error, outcome)

    def model(self, _request: ArmModelQuery) -> ArmModel:
        if self._model is None:
            raise ServiceError("unavailable", f"the robot at {self.settings.host} has not been connected: no model yet")
        return self._model

    def stop(self, request: StopRequest) -> StopReply:
        return StopReply(stopping=self.loop.request_stop(request.reason))

    def on_gone(self, name: str) -> None:
        """The watchdog: no trajectory goes on without its commander (gone, or this arm cut off from it)."""
        if name == COMMANDER:
            stopped = self.loop.request_stop(f"{COMMANDER} is gone (watchdog)")
            self.log.warning("watchdog: %s is gone: %s", COMMANDER, "stopping" if stopped else "nothing runs")

    @staticmethod
    def on_hand(work: Callable[[R], GripperReply]) -> Callable[[R], GripperReply]:
        def handler(request: R) -> GripperReply:
            try:
                return work(request)
            except GripperFailed as exc:
                raise ServiceError("unavailable", str(exc)) from exc

        return handler

    def close(self) -> None:
        self.loop.request_stop("the driver stops")
        self.loop.close()
        self.hand.close()


def setup(node) -> Callable[[], None]:
    robot = load_cell_config().robot
    if robot != "fr3":  # libfranka 0.21 speaks the FR3's server version 10; a Panda's system needs below 0.10
        raise ValueError(
            f"the cell config says robot: {robot}, and this driver (pylibfranka, libfranka 0.21) drives an FR3 only: "
            "a Panda needs libfranka below 0.10 (docs/hardware.md's version matrix)"
        )
    arm = FrankaArm(FrankaSettings(), FR3_LIMITS, node.publisher(endpoints.arm_state), node.log)
    arm.start()
    node.serve(endpoints.arm_execute, arm.execute, workers=2)  # the second answers "busy"
    node.serve(endpoints.arm_stop, arm.stop)
    node.serve(endpoints.arm_model, arm.model)
    watchdog = Liveliness.of_cell(node.session, node.keys, on_gone=arm.on_gone)
    node.serve(endpoints.gripper_move, arm.on_hand(arm.hand.move))
    node.serve(endpoints.gripper_grasp, arm.on_hand(arm.hand.grasp))

    def cleanup() -> None:
        watchdog.close()
        arm.close()

    return cleanup
