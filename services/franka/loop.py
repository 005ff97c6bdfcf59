"""The driver's robot thread: it alone talks to the robot. Between motions it reads the robot's state
continuously (libfranka queues states: a reader that pauses gets old ones); during a motion it runs the
1 kHz joint position loop, one Follower step per cycle. Every state it reads goes to `on_state`.

The robot is a `RobotPort` (services/franka/robot.py wraps pylibfranka in one; the tests use a fake), so
this module imports no libfranka: its errors arrive as RobotGone (the connection) and RobotFault (the
robot stopped the motion: a reflex). After a fault, automatic error recovery runs before the next command.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from services.franka.follower import Follower, Outcome, Plan
from sonrt.robot_model import JointLimits

log = logging.getLogger("sonrt.franka")

RECONNECT_WAIT_S = 0.5  # between attempts to reach a robot that is gone


class RobotGone(RuntimeError):
    """The connection to the robot is lost (libfranka's NetworkException): the port must be replaced."""


class RobotFault(RuntimeError):
    """The robot stopped the motion itself (libfranka's ControlException: a reflex, a limit)."""


@dataclass(frozen=True)
class Reading:
    q: np.ndarray
    dq: np.ndarray
    time_s: float  # the controller's clock
    success_rate: float = 1.0  # libfranka's control_command_success_rate (in a motion)
    contacts: tuple[str, ...] = ()  # parts over their contact threshold (libfranka's joint/cartesian_contact)


class MotionPort(Protocol):
    def read(self) -> tuple[Reading, float]: ...  # the state, and the controller time since the last read

    def write(self, q: np.ndarray, finished: bool) -> None: ...


class RobotPort(Protocol):
    def read(self) -> Reading: ...

    def start_motion(self) -> MotionPort: ...

    def recover(self) -> None: ...

    def close(self) -> None: ...


@dataclass
class MotionStats:
    """One motion's loop figures (bench/franka.py prints them)."""

    cycles: int = 0
    missed: int = 0  # cycles whose controller time advanced by more than one period
    lowest_success_rate: float = 1.0
    tracking: list[float] = field(default_factory=list)  # each cycle's largest joint error [rad]

    def tracking_percentile(self, percent: float) -> float:
        return float(np.percentile(self.tracking, percent)) if self.tracking else 0.0


@dataclass
class Job:
    plan: Plan
    future: Future
    follower: Follower | None = None
    stats: MotionStats | None = None
    stop_reason: str | None = None  # a stop asked for before its motion began


class ArmLoop:
    def __init__(
        self,
        connect: Callable[[], RobotPort],
        limits: JointLimits,
        on_state: Callable[[Reading], None],
        lag_limit: float,
    ):
        self._connect, self.limits, self._on_state, self.lag_limit = connect, limits, on_state, lag_limit
        self._jobs: queue.Queue[Job] = queue.Queue()
        self._job: Job | None = None
        self._queued: list[Job] = []  # accepted, not begun
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._robot: RobotPort | None = None
        self.fault: str | None = None  # a reflex not yet recovered from
        self.latest: Reading | None = None
        self.connected = threading.Event()
        self._last_error: str | None = None
        self.last_stats: MotionStats | None = None
        self._thread = threading.Thread(target=self._run, name="franka:robot", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._closed.set()
        self._thread.join(timeout=5.0)

    def run(self, plan: Plan) -> Future:
        """Queue a checked plan; its future gets the Outcome (or a RobotGone while it waits)."""
        job = Job(plan, Future())
        with self._lock:
            self._queued.append(job)
        self._jobs.put(job)
        return job.future

    def request_stop(self, reason: str) -> bool:
        """Stop the motion in flight with the jerk-limited ramp (thread-safe); False when none runs."""
        with self._lock:
            if self._job is not None and self._job.follower is not None:
                self._job.follower.request_stop(reason)
                return True
            for job in self._queued:  # accepted but not begun: it stops as it begins
                job.stop_reason = job.stop_reason or reason
            return bool(self._queued)

    # the robot thread
    def _run(self) -> None:
        while not self._closed.is_set():
            try:
                if self._robot is None:
                    self._robot = self._connect()
                    self.connected.set()
                    self._last_error = None
                self._serve(self._robot)
            except RobotGone as exc:
                self._lost(str(exc))
            except Exception as exc:  # a connection that cannot be made (version, network): said, then retried
                if str(exc) != self._last_error:  # once, not every retry
                    log.error("robot: %s (retrying every %g s)", exc, RECONNECT_WAIT_S)
                self._last_error = str(exc)
                self._lost(str(exc))
        if self._robot is not None:
            self._robot.close()

    def _lost(self, why: str) -> None:
        self.connected.clear()
        self.latest = None
        if self._robot is not None:
            log.warning("robot gone (%s): reconnecting", why)
            self._robot.close()
        self._robot = None
        for pending in self._drain():
            with self._lock:
                self._queued.remove(pending)
            if not pending.future.done():
                pending.future.set_exception(RobotGone(f"the robot is gone: {why}"))
        self._closed.wait(RECONNECT_WAIT_S)

    def _drain(self) -> list[Job]:
        jobs = []
        while True:
            try:
                jobs.append(self._jobs.get_nowait())
            except queue.Empty:
                return jobs

    def _serve(self, robot: RobotPort) -> None:
        while not self._closed.is_set():
            self._state(robot.read())
            try:
                job = self._jobs.get_nowait()
            except queue.Empty:
                continue
            try:
                if self.fault is not None:
                    log.warning("automatic error recovery before the next command (after: %s)", self.fault)
                    robot.recover()
                    self.fault = None
                job.future.set_result(self._motion(robot, job))
            except RobotGone as exc:
                with self._lock:
                    if job in self._queued:
                        self._queued.remove(job)
                job.future.set_exception(RobotGone(f"the robot is gone: {exc}"))
                raise

    def _state(self, reading: Reading) -> None:
        self.latest = reading
        self._on_state(reading)

    def _motion(self, robot: RobotPort, job: Job) -> Outcome:
        start = self.latest.q if self.latest is not None else job.plan.q[0]
        follower = Follower(job.plan, start, self.limits, self.lag_limit)
        stats = MotionStats()
        with self._lock:
            job.follower, job.stats, self._job = follower, stats, job
            self._queued.remove(job)
            if job.stop_reason is not None:
                follower.request_stop(job.stop_reason)
        try:
            return self._cycles(robot.start_motion(), follower, stats)
        except RobotFault as exc:
            self.fault = str(exc)
            return follower.fail(
                f"stopped by the robot's reflex: {exc}; automatic error recovery runs before the next command"
            )
        finally:
            with self._lock:
                self._job = None
            self.last_stats = stats
            log.info(
                "motion: %d cycles, %d missed, lowest control_command_success_rate %.3f, "
                "tracking error p50 %.5f p99 %.5f rad",
                stats.cycles,
                stats.missed,
                stats.lowest_success_rate,
                stats.tracking_percentile(50),
                stats.tracking_percentile(99),
            )

    def _cycles(self, motion: MotionPort, follower: Follower, stats: MotionStats) -> Outcome:
        contacts: dict[str, float] = {}
        while True:
            reading, dt = motion.read()
            self._state(reading)
            for part in reading.contacts:
                contacts.setdefault(part, reading.time_s)
            stats.cycles += 1
            stats.missed += max(0, int(round(dt / 0.001)) - 1)
            stats.lowest_success_rate = min(stats.lowest_success_rate, reading.success_rate)
            q, last = follower.step(dt, reading.q, reading.dq)
            stats.tracking.append(follower.error)
            motion.write(q, last)
            if last:
                assert follower.outcome is not None
                follower.outcome.contacts = contacts
                return follower.outcome
