"""The `Cell` over Zenoh: motion, perception, the robot's gripper and arm state (schemas/arm.py) and the sorter.

Only what those services report is used, never simulation truth. Every request goes through `_call`,
which turns a reply error into `StepFailed` and a service whose liveliness token disappears (before
or during the request) into `DependencyLost`, so the job can pause instead of hanging on a timeout.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pydantic

from schemas import endpoints
from schemas.arm import ArmState, GripperMove
from schemas.calibration import (
    BoardObservation,
    BoardRequest,
    CalibrationSolveReply,
    CalibrationSolveRequest,
    CalibrationViewsRequest,
    PlannedView,
)
from schemas.common import StopRequest, Token, Vec3
from schemas.config import CellConfig
from schemas.executive import UNKNOWN_OBJECT
from schemas.interface import Query, Rep, Req, Role
from schemas.motion import DEFAULT_SPEED_FACTOR, BookObstacle, MotionExecuteReply, MotionRequest, Strategy
from schemas.perception import RowFrameReply, RowFrameRequest, ScanRequest, ShelfState
from schemas.sorter import PlanRequest
from schemas.target import TargetToken
from services.executive.cell import DependencyLost, GraspResult, Obstacle, PlaceAhead, Plan, ShelfScan, StepFailed
from services.executive.fingers import FingerWatch
from sonrt.bus import Liveliness, RequestFailed, ServiceNode
from sonrt.config import load_cell_config
from sonrt.robot_model import GRIPPER_MAX_WIDTH

log = logging.getLogger("sonrt.executive")

# The roles the job needs (liveliness tokens, by role: in sim one process fills the arm and the camera).
DEPENDENCIES = (Role.ARM, Role.CAMERA, Role.PERCEPTION, Role.SORTER, Role.MOTION)
LIVELINESS_SETTLE_S = 2.0
# What a request needs besides the role it goes to: motion executes on the arm, perception captures with
# the camera. The arm cut off mid-request pauses the job at once; the service asked would otherwise wait
# on for the arm, or answer after it is back, as if nothing had happened.
DOWNSTREAM = {Role.MOTION: frozenset({Role.ARM}), Role.PERCEPTION: frozenset({Role.CAMERA})}
# Failures that may be a lost service whose token has not gone yet: no answer from the service asked, or
# its word that the arm did not answer it (motion's arm_unreachable, perception's unavailable camera).
UNANSWERED_KINDS = frozenset({"timeout", "arm_unreachable", "unavailable"})
ARM_STATE_WAIT_S = 2.0
ARRIVED_TOLERANCE_RAD = 0.02  # an arm state this close to a motion's last sample was taken at its end


def scan_from_state(state: ShelfState, cell: CellConfig) -> ShelfScan:
    """Perception's shelf state as the job reads it: an object of no known color is `UNKNOWN_OBJECT` in its
    slot, an obstacle the size of the cell's largest book where a book would stand."""
    handled = ("outside_shelf", "lying", "unknown_occupied")
    problems = tuple(f"{a.kind} at slot {a.slot}: {a.detail}" for a in state.anomalies if a.kind not in handled)
    off_shelf = tuple(c for a in state.anomalies if a.kind == "outside_shelf" for c in (a.classes or ["unknown"]))
    unknown = {a.slot for a in state.anomalies if a.kind == "unknown_occupied"}
    slots = tuple(UNKNOWN_OBJECT if k in unknown else token for k, token in enumerate(state.slots))
    return ShelfScan(
        lying={a.slot: a.classes[0] if a.classes else "unknown" for a in state.anomalies if a.kind == "lying"},
        slots=slots,
        centroids={b.slot: b.center for b in state.books} | {k: cell.book_center(k) for k in unknown},
        sizes={b.slot: b.size for b in state.books} | {k: cell.book_size() for k in unknown},
        problems=problems,
        off_shelf=off_shelf,
        mount_check=state.mount_check,
        capture_s=state.capture_s,
    )


def obstacle_messages(obstacles: Sequence[Obstacle]) -> list[BookObstacle]:
    return [BookObstacle(centroid=o.center, size=o.size) for o in obstacles]


class ZenohCell:
    def __init__(
        self,
        node: ServiceNode,
        dependencies: Sequence[str] = DEPENDENCIES,
        strategy: Strategy = "direct",
        speed_factor: float = DEFAULT_SPEED_FACTOR,
        config: CellConfig | None = None,
    ):
        self.node = node
        self.config = config or load_cell_config()
        self.strategy = strategy
        self.speed_factor = speed_factor
        self.keys = node.keys
        self.dependencies = tuple(dependencies)
        self._changed = threading.Condition()
        self._arm_state: ArmState | None = None
        self._arm_states = 0  # how many arrived: a state newer than a given moment is one counted after it
        self._finger_watch: FingerWatch | None = None
        self._calls = ThreadPoolExecutor(max_workers=2, thread_name_prefix="executive:call")
        # wakes the waits below on a change
        self._liveliness = Liveliness.of_cell(node.session, self.keys, self._changed)
        node.subscribe(endpoints.arm_state, self._on_arm_state)

    def close(self) -> None:
        self._liveliness.close()
        self._calls.shutdown(wait=False, cancel_futures=True)

    # what the bus tells us
    def _on_arm_state(self, state: ArmState) -> None:
        with self._changed:
            self._arm_state = state
            self._arm_states += 1
            watch = self._finger_watch
            fire = watch is not None and watch.update(state.gripper_width)
            self._changed.notify_all()
        if fire:
            watch.callback()

    def _notify(self) -> None:
        with self._changed:
            self._changed.notify_all()

    # liveliness
    def missing_services(self) -> set[str]:
        return set(self.dependencies) - self._liveliness.names

    def wait_for_services(
        self, names: set[str], timeout_s: float, interrupted: Callable[[], bool] = lambda: False
    ) -> set[str]:
        return self._liveliness.wait_for(names, timeout_s, interrupted)

    def stop(self) -> None:
        """Stop the primitive in flight (motion starts no further step and the arm stops its trajectory where
        it is), and wake the waits in progress so they look at their interruption again."""
        try:
            answer = self.node.ask(endpoints.motion_stop, StopRequest(reason="the executive stopped the job"))
            if answer.stopping:
                log.info("motion is stopping the primitive in flight")
        except RequestFailed as exc:  # motion gone: nothing of it is moving the arm
            log.warning("motion did not take the stop: %s", exc)
        self._notify()

    def _call(self, endpoint: Query[Req, Rep], message: Req) -> Rep:
        """A request that ends early with DependencyLost when the role that serves it, or a role it needs for
        this (DOWNSTREAM), disappears while it waits."""
        service, key, timeout_s = endpoint.server, self.keys.of(endpoint), endpoint.timeout_s
        needed = {service} | (DOWNSTREAM.get(service, frozenset()) & set(self.dependencies))
        if lost := needed & self.missing_services():
            raise DependencyLost(lost, f"before the request on {key}")
        future: Future[Rep] = self._calls.submit(self.node.ask, endpoint, message)
        future.add_done_callback(lambda _f: self._notify())
        with self._changed:
            self._changed.wait_for(lambda: future.done() or not needed <= self._liveliness.names, timeout_s + 1.0)
        if not future.done():
            raise DependencyLost(needed - self._liveliness.names, f"during the request on {key}")
        try:
            return future.result()
        except RequestFailed as exc:
            if exc.kind in UNANSWERED_KINDS:
                # A query ends without a reply as soon as its queryable's process dies or is cut off (here, or
                # downstream: motion's request to the arm), which can be before the router reports the
                # liveliness token gone: give that news a moment to arrive.
                with self._changed:
                    self._changed.wait_for(lambda: not needed <= self._liveliness.names, LIVELINESS_SETTLE_S)
            if lost := needed & self.missing_services():
                raise DependencyLost(lost, exc.message) from exc
            raise StepFailed(f"{service}: {exc.kind}: {exc.message}", exc.kind) from exc

    # sorter
    def plan(self, current: Sequence[Token], target: Sequence[TargetToken]) -> Plan:
        try:
            request = PlanRequest(current=list(current), target=list(target))
        except pydantic.ValidationError as exc:
            return Plan(False, (), f"not a sorter request: {exc.errors(include_url=False)[0]['msg']}")
        try:
            answer = self._call(endpoints.sorter_plan, request)
        except StepFailed as exc:
            if exc.kind == "invalid_request":  # refused with a reason: as good as infeasible
                return Plan(False, (), str(exc))
            raise
        return Plan(answer.feasible, tuple(answer.moves), answer.reason)

    # perception
    def scan(self, rows: Sequence[int]) -> ShelfScan:
        state = self._call(endpoints.perception_scan, ScanRequest(rows=list(rows)))
        return scan_from_state(state, self.config)

    # the hand
    def gripper_width(self) -> float:
        return self._fresh_arm_state().gripper_width

    def _fresh_arm_state(self, at_q: Sequence[float] | None = None) -> ArmState:
        """An arm state that arrived after this call began and, given `at_q` (where a motion ended), shows
        the arm there: states published during a motion can still arrive after its reply, so "arrived
        later" alone may be a width from the middle of the motion (a closing, an opening)."""

        def arrived(seen: int) -> bool:
            if self._arm_states <= seen:
                return False
            return at_q is None or float(np.max(np.abs(np.subtract(self._arm_state.q, at_q)))) < ARRIVED_TOLERANCE_RAD

        with self._changed:
            seen = self._arm_states
            at_end = self._changed.wait_for(lambda: arrived(seen), ARM_STATE_WAIT_S)
            state = self._arm_state if self._arm_states > seen else None
        if state is None:
            raise DependencyLost({Role.ARM}, f"no arm state on {self.keys.arm_state} for {ARM_STATE_WAIT_S:g} s")
        if not at_end:
            log.warning("no arm state at the motion's end within %g s; using the latest", ARM_STATE_WAIT_S)
        return state

    def release(self) -> float:
        reply = self._call(endpoints.gripper_move, GripperMove(width=GRIPPER_MAX_WIDTH))
        return reply.duration_s

    # motion
    def _execute(self, request: MotionRequest, watch: FingerWatch | None = None) -> MotionExecuteReply:
        with self._changed:
            self._finger_watch = watch
        try:
            return self._call(endpoints.motion_execute, request)
        finally:
            with self._changed:
                self._finger_watch = None

    def _request(self, primitive: str, obstacles: Sequence[Obstacle], **fields) -> MotionRequest:
        return MotionRequest(
            primitive=primitive,
            obstacles=obstacle_messages(obstacles),
            strategy=self.strategy,
            speed_factor=self.speed_factor,
            **fields,
        )

    def _place_request(
        self, slot: int, size: Vec3, obstacles: Sequence[Obstacle], then_view: int | None
    ) -> MotionRequest:
        """One way to ask for a place, so that a place planned ahead during the pick is the one asked for."""
        return self._request("place", obstacles, slot=slot, book_size=size, row=then_view)

    def _motion(
        self, primitive: str, obstacles: Sequence[Obstacle], watch: FingerWatch | None = None, **fields
    ) -> MotionExecuteReply:
        return self._execute(self._request(primitive, obstacles, **fields), watch)

    def view(self, row: int, obstacles: Sequence[Obstacle]) -> float:
        # The job never looks with a book in the hand (it would fill the camera's view): views go empty-handed.
        return self._motion("view", obstacles, row=row).executed_duration_s

    def pick(
        self,
        slot: int,
        book: Obstacle,
        item: str,
        obstacles: Sequence[Obstacle],
        on_grasp: Callable[[], None],
        then: PlaceAhead | None = None,
    ) -> GraspResult:
        watch = FingerWatch(closing=True, callback=on_grasp)
        ahead = None if then is None else self._place_request(then.slot, then.size, then.obstacles, then.then_view)
        try:
            reply = self._motion("pick", obstacles, watch, centroid=book.center, book_size=book.size, then=ahead)
        except StepFailed as exc:
            # motion stops at a grasp that closes on nothing, with the hand still at the book: a failed grasp
            if exc.kind == "arm_error" and "grasp" in str(exc):
                return GraspResult(width=self.gripper_width(), holding=False, motion_s=0.0)
            if exc.kind == "arm_stopped":
                # Stopped on its way to the book or out with it: the job judges the grasp by the width,
                # and the next motion backs out of the shelf from where the arm is.
                log.warning("the pick of %s in slot %d was stopped: %s", item, slot, exc)
                return GraspResult(width=self.gripper_width(), holding=False, motion_s=0.0, stopped=str(exc))
            raise
        grasps = [o for step, o in zip(reply.plan.steps, reply.steps) if step.kind == "gripper_grasp"]
        holding = bool(grasps) and all(o.holding for o in grasps)
        width = self._fresh_arm_state(at_q=reply.plan.final_q()).gripper_width  # after the lift and retreat
        return GraspResult(width=width, holding=holding, motion_s=reply.executed_duration_s)

    def place(
        self,
        slot: int,
        item: str,
        size: Vec3,
        obstacles: Sequence[Obstacle],
        on_release: Callable[[], None],
        then_view: int | None = None,
    ) -> float:
        watch = FingerWatch(closing=False, callback=on_release)
        return self._execute(self._place_request(slot, size, obstacles, then_view), watch).executed_duration_s

    def home(self, obstacles: Sequence[Obstacle]) -> float:
        return self._motion("home", obstacles).executed_duration_s

    def move_to(self, q: Sequence[float], obstacles: Sequence[Obstacle]) -> float:
        return self._motion("joints", obstacles, q_goal=list(q)).executed_duration_s

    # calibration
    def calibration_views(self, count: int) -> list[PlannedView]:
        request = CalibrationViewsRequest(count=count)
        return self._call(endpoints.motion_calibration_views, request).views

    def observe_board(self) -> BoardObservation:
        return self._call(endpoints.perception_board, BoardRequest())

    def solve_calibration(self, observations: Sequence[BoardObservation]) -> CalibrationSolveReply:
        request = CalibrationSolveRequest(observations=list(observations))
        return self._call(endpoints.perception_calibration_solve, request)

    # the operator console
    def row_frame(self, row: int) -> RowFrameReply:
        """Perception's latest frame of `row` with its detections drawn (no capture: the console's looking
        never moves or waits for the arm). Off the job's call pool, so it never queues behind a job's call."""
        if Role.PERCEPTION in self.missing_services():  # at once, not after a timeout
            raise DependencyLost({Role.PERCEPTION}, "before the request for a row's frame")
        return self.node.ask(endpoints.perception_frame, RowFrameRequest(row=row))
