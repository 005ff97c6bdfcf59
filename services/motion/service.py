"""motion on the bus: plan a primitive (`motion_plan`), or plan and run it on the arm (`motion_execute`);
`motion_stop` stops the one in flight (no further step, and the arm stops its trajectory);
`motion_calibration_views` plans the arm configurations that show the camera the calibration board,
aimed with the camera mount in force (`sonrt.calibration.MountFollower`).

The start configuration is the request's `q_start`, else the latest arm state. Planning is pure
(services.motion.primitives); this module only wires it to keys and to the arm's interface.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from schemas import endpoints
from schemas.arm import (
    ArmState,
    CameraInfoQuery,
    CameraIntrinsics,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    GripperReply,
    JointTrajectory,
)
from schemas.calibration import CalibrationViewsReply, CalibrationViewsRequest, PlannedView
from schemas.common import StopReply, StopRequest
from schemas.interface import Query, Rep, Req
from schemas.keys import Keys
from schemas.motion import MotionExecuteReply, MotionPlanReply, MotionRequest
from schemas.settings import MotionSettings
from services.motion.ahead import PlannedAhead, usable
from services.motion.calibration_views import ViewPlanningError, rotation_spans_deg
from services.motion.executor import ExecutionError, execute_plan, plan_reply
from services.motion.primitives import Planner, PlanningError
from sonrt.bus import RequestFailed, ServiceError
from sonrt.calibration import MountFollower
from sonrt.camera import mount_transform
from sonrt.fleet import in_a_fleet, load_fleet
from sonrt.robot_description import ArmModelCheck, ArmModelRefused
from sonrt.shared import serve_stats, served_configs
from sonrt.transforms import as_pose

log = logging.getLogger("sonrt.motion")

ARM_STATE_WAIT_S = 2.0  # for the first arm state after start-up
# The arm replies when a trajectory has run (in sim time, possibly paced by the wall clock) and settled.
EXECUTE_TIMEOUT_MARGIN_S = 20.0


class ZenohArm:
    """The arm's interface (schemas/arm.py) as requests to the arm service of the cell of `keys`."""

    def __init__(self, node, keys: Keys):
        self.node = node
        self.keys = keys
        self.trajectories = node.publisher(endpoints.motion_trajectories, keys=keys)

    def _request(self, endpoint: Query[Req, Rep], message: Req, timeout_s: float | None = None) -> Rep:
        try:
            return self.node.ask(endpoint, message, timeout_s, cell=self.keys.cell)
        except RequestFailed as exc:
            unreachable = exc.kind == "timeout"  # no answer: the arm is gone or cut off, not failing a step
            raise ExecutionError(f"arm: {exc.kind}: {exc.message}", [], [], unreachable=unreachable) from exc

    def execute(self, trajectory: JointTrajectory) -> ExecuteReply:
        timeout = 2 * trajectory.samples[-1].t + EXECUTE_TIMEOUT_MARGIN_S
        self.trajectories.put(trajectory)  # what the arm is told to do, for the recorder
        return self._request(endpoints.arm_execute, trajectory, timeout)

    def gripper_move(self, request: GripperMove) -> GripperReply:
        return self._request(endpoints.gripper_move, request)

    def stop(self, reason: str) -> bool:
        """Stop the arm's trajectory in flight; False when none was running (or the arm did not answer)."""
        try:
            return self.node.ask(endpoints.arm_stop, StopRequest(reason=reason), cell=self.keys.cell).stopping
        except RequestFailed as exc:
            log.warning("the arm did not take the stop: %s", exc)
            return False

    def gripper_grasp(self, request: GripperGrasp) -> GripperReply:
        return self._request(endpoints.gripper_grasp, request)

    def camera_intrinsics(self) -> CameraIntrinsics:
        """The camera's own intrinsics (`camera/info`: a real camera's factory calibration, the simulator's
        config), which the calibration views are planned for."""
        try:
            return self.node.ask(endpoints.camera_info, CameraInfoQuery(), cell=self.keys.cell).intrinsics
        except RequestFailed as exc:
            raise ServiceError("unavailable", f"the camera's intrinsics (camera/info): {exc}") from exc


class MotionService:
    def __init__(self, planner: Planner, arm, model_check: ArmModelCheck, mount: MountFollower | None = None):
        self.planner = planner
        self.arm = arm
        self.model_check = model_check  # what runs on the arm waits for its model to pass
        self.mount = mount
        self._state_lock = threading.Lock()
        self._state_arrived = threading.Condition(self._state_lock)
        self._sim_time = float("-inf")  # of the latest arm state
        self._first_state = threading.Event()
        self._q: list[float] | None = None
        self._fingers: float | None = None  # the gripper width with the latest state
        self._stop_reason: str | None = None  # set by a stop request while a primitive runs
        self._executing = threading.Lock()
        self._planning = threading.Lock()  # one plan at a time: the planner's models are not for two threads
        self._ahead: threading.Thread | None = None  # planning the place a pick asked for ('then')
        self._planned_ahead: PlannedAhead | None = None

    def on_arm_state(self, state: ArmState) -> None:
        with self._state_lock:
            self._q = state.q
            self._fingers = state.gripper_width
            self._sim_time = state.sim_time
            self._state_arrived.notify_all()
        self._first_state.set()

    def _await_state_after(self, sim_time: float) -> None:
        """Until an arm state from `sim_time` on has arrived: the next plan must start where this execution
        ended, not at a state still on its way (a loaded machine delivers them late)."""
        with self._state_arrived:
            self._state_arrived.wait_for(lambda: self._sim_time >= sim_time, ARM_STATE_WAIT_S)

    def _q_start(self, given: list[float] | None) -> np.ndarray:
        if given is None:
            self._first_state.wait(ARM_STATE_WAIT_S)
        with self._state_lock:
            q_start = given or self._q
        if q_start is None:
            raise ServiceError("unavailable", "no arm state received yet: give q_start or start the arm")
        return np.array(q_start)

    def plan(self, request: MotionRequest) -> MotionPlanReply:
        q_start = self._q_start(request.q_start)
        with self._state_lock:
            fingers = self._fingers if request.q_start is None else None
        try:
            with self._planning:
                return plan_reply(request.primitive, self.planner.plan(request, q_start, fingers))
        except PlanningError as exc:
            raise ServiceError(exc.kind, exc.message) from exc
        except ValueError as exc:
            raise ServiceError("invalid_request", str(exc)) from exc

    def _plan_ahead(self, request: MotionRequest, q_start: np.ndarray) -> None:
        """Plan `request` from `q_start` on a thread of its own, for the next execute to take."""

        def run() -> None:
            try:
                with self._planning:
                    plan = plan_reply(request.primitive, self.planner.plan(request, q_start))
            except (PlanningError, ValueError) as exc:
                log.info("planning the %s ahead failed (it is planned again when asked): %s", request.primitive, exc)
                plan = None
            self._planned_ahead = PlannedAhead(request, q_start, plan)

        self._ahead = threading.Thread(target=run, name="motion:ahead", daemon=True)
        self._ahead.start()

    def _take_planned_ahead(self, request: MotionRequest) -> MotionPlanReply | None:
        """The plan made ahead, if it is the one `request` asks for now; either way it is used up."""
        if self._ahead is None:
            return None
        self._ahead.join()
        ahead, self._ahead, self._planned_ahead = self._planned_ahead, None, None
        if ahead is None:
            return None
        plan, why = usable(ahead, request, self._q_start(None))
        log.info(
            "%s to slot %s: %s", ahead.request.primitive, ahead.request.slot, why if plan else f"planned anew ({why})"
        )
        return plan

    def _verify_arm_model(self) -> None:
        try:
            self.model_check.verify()
        except ArmModelRefused as exc:
            raise ServiceError("unavailable" if exc.unavailable else "arm_error", str(exc)) from exc

    def execute(self, request: MotionRequest) -> MotionExecuteReply:
        self._verify_arm_model()
        with self._executing:
            self._stop_reason = None  # a stop asked for before this primitive began is not for it
            asked = time.perf_counter()
            planned = self._take_planned_ahead(request)
            ahead = planned is not None
            if planned is None:
                planned = self.plan(request)
            planning_s = time.perf_counter() - asked
            end = planned.final_q()
            if request.then is not None and end is not None:
                self._plan_ahead(request.then, np.array(end))
            with self._state_lock:
                began = self._sim_time  # at or before the execution's start
            try:
                reply = execute_plan(self.arm, planned, lambda: self._stop_reason)
            except ExecutionError as exc:
                self._await_state_after(began + sum(o.duration_s for o in exc.outcomes))
                kind = "arm_stopped" if exc.stopped else "arm_unreachable" if exc.unreachable else "arm_error"
                raise ServiceError(kind, str(exc)) from exc
            self._await_state_after(began + reply.executed_duration_s)
            return reply.model_copy(update={"planning_s": planning_s, "planned_ahead": ahead})

    def calibration_views(self, request: CalibrationViewsRequest) -> CalibrationViewsReply:
        camera = self.mount.camera if self.mount is not None else self.planner.cell.camera
        mount = mount_transform(camera)
        self._verify_arm_model()
        try:
            intrinsics = self.arm.camera_intrinsics()
            views = self.planner.calibration_views(
                request.count, mount, camera.mount_frame, self._q_start(None), intrinsics
            )
        except ViewPlanningError as exc:
            raise ServiceError("unreachable", str(exc)) from exc
        return CalibrationViewsReply(
            views=[PlannedView(label=v.label, q=v.q.tolist(), camera=as_pose(v.base_from_camera)) for v in views],
            rotation_span_deg=rotation_spans_deg([v.base_from_camera for v in views]),
            mount=camera.mount,
        )

    def stop(self, request: StopRequest) -> StopReply:
        """No further step of the primitive in flight starts, and the arm stops the trajectory it runs."""
        if not self._executing.locked():
            return StopReply(stopping=False)
        self._stop_reason = request.reason
        self.arm.stop(request.reason)
        log.info("stopping the primitive in flight: %s", request.reason)
        return StopReply(stopping=True)


def setup(node) -> Callable[[], None]:
    """One MotionService per cell this process serves (each with that cell's config, arm and mount);
    planning is stateless given them, so motion is shared across a fleet or pooled (SONRT_FLEET_*)."""
    fleet, settings = load_fleet(cell=node.keys.cell), MotionSettings()
    services: dict[str, MotionService] = {}
    for cell, config in served_configs(fleet).items():
        keys = Keys(cell)
        planner = Planner(config, settings=settings)
        # a calibration drops the kept IK candidates: they do not depend on the mount today, but a camera
        # body in the collision scene would make them
        mount = MountFollower(
            node,
            planner.cell.camera,
            lambda _camera, p=planner: p.ik_cache.clear(),
            keys=keys,
            from_file=not in_a_fleet(),
        )
        service = MotionService(planner, ZenohArm(node, keys), ArmModelCheck(node, cell, config.robot), mount)
        node.subscribe(endpoints.arm_state, service.on_arm_state, keys=keys)
        services[cell] = service
    node.serve_shared(endpoints.motion_plan, {cell: service.plan for cell, service in services.items()}, fleet.ids)
    node.serve_shared(endpoints.motion_execute, {cell: s.execute for cell, s in services.items()}, fleet.ids)
    node.serve_shared(endpoints.motion_stop, {cell: service.stop for cell, service in services.items()}, fleet.ids)
    node.serve_shared(
        endpoints.motion_calibration_views,
        {cell: service.calibration_views for cell, service in services.items()},
        fleet.ids,
    )
    node.cells = tuple(services)
    serve_stats(node)

    def report_ik_cache() -> None:
        for cell, service in services.items():
            cache = service.planner.ik_cache
            log.info(
                "%s: IK candidates kept and asked again: %d hits of %d (%.0f%%)",
                cell,
                cache.hits,
                cache.hits + cache.misses,
                100 * cache.hit_rate,
            )

    return report_ik_cache
