"""The Franka hand on a thread of its own: libfranka's gripper calls block for as long as the fingers
move, so requests queue here and, between them, the thread reads the width for the arm's state. The
contract's `holding` is decided here (pure: `holding`)."""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Protocol

from schemas.arm import GripperGrasp, GripperMove, GripperReply

log = logging.getLogger("sonrt.franka")

READ_PERIOD_S = 0.05  # how often the idle thread reads the width
RECONNECT_WAIT_S = 0.5


class GripperFailed(RuntimeError):
    """The hand cannot be reached (or was lost): the request gets an error reply."""


@dataclass(frozen=True)
class GripperReading:
    width: float
    grasped: bool  # the hand's own is_grasped
    time_s: float


class HandPort(Protocol):
    def read(self) -> GripperReading: ...

    def move(self, width: float, speed: float) -> bool: ...

    def grasp(self, width: float, speed: float, force: float, inner: float, outer: float) -> bool: ...


def holding(request: GripperGrasp, succeeded: bool, after: GripperReading) -> bool:
    """The contract's `holding`: the grasp succeeded, the hand says it grasps, and the width is within
    `width` - epsilon_inner .. `width` + epsilon_outer (checked here too: not every hand's success says so)."""
    within = request.width - request.epsilon_inner <= after.width <= request.width + request.epsilon_outer
    return succeeded and after.grasped and within


class GripperWorker:
    def __init__(self, connect: Callable[[], HandPort]):
        self._connect = connect
        self._hand: HandPort | None = None
        self._jobs: queue.Queue[tuple[Callable[[HandPort], GripperReply], Future] | None] = queue.Queue()
        self.width = 0.0  # the last width read, for the arm's state
        self._thread = threading.Thread(target=self._run, name="franka:gripper", daemon=True)
        self._closed = threading.Event()
        self._last_error: str | None = None

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._closed.set()
        self._jobs.put(None)
        self._thread.join(timeout=5.0)

    def move(self, request: GripperMove) -> GripperReply:
        def job(hand: HandPort) -> GripperReply:
            before = hand.read()
            hand.move(request.width, request.speed)
            return self._reply(hand, before, lambda after: False)

        return self._call(job)

    def grasp(self, request: GripperGrasp) -> GripperReply:
        def job(hand: HandPort) -> GripperReply:
            before = hand.read()
            ok = hand.grasp(request.width, request.speed, request.force, request.epsilon_inner, request.epsilon_outer)
            return self._reply(hand, before, lambda after: holding(request, ok, after))

        return self._call(job)

    def _reply(self, hand: HandPort, before: GripperReading, held: Callable[[GripperReading], bool]) -> GripperReply:
        after = hand.read()
        self.width = after.width
        return GripperReply(
            width=after.width,
            holding=held(after),
            sim_time=after.time_s,
            duration_s=max(0.0, after.time_s - before.time_s),
        )

    def _call(self, job: Callable[[HandPort], GripperReply]) -> GripperReply:
        future: Future = Future()
        self._jobs.put((job, future))
        return future.result()

    def _run(self) -> None:
        while not self._closed.is_set():
            try:
                item = self._jobs.get(timeout=READ_PERIOD_S)
            except queue.Empty:
                item = None
            if self._closed.is_set():
                return
            try:
                hand = self._hand = self._hand or self._connect()
                if item is None:
                    self.width = hand.read().width
                    continue
                self._last_error = None
                job, future = item
                future.set_result(job(hand))
            except Exception as exc:  # the hand gone: the request in hand says so, the next one reconnects
                if str(exc) != self._last_error:  # once, not every retry
                    log.warning("gripper: %s", exc)
                self._last_error = str(exc)
                self._hand = None
                if item is not None:
                    item[1].set_exception(GripperFailed(str(exc)))
                self._closed.wait(RECONNECT_WAIT_S)
