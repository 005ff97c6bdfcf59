"""sim_arm on the bus: the robot's interface (docs/arm-contract.md: state, execute, stop, gripper,
camera) and, apart from it, the sim's own (reset, truth, disturb, fault).

One physics thread owns the simulator. Queryable handlers hand their work to it and wait, so requests
never mutate the simulation concurrently; between requests the thread lets sim time pass at the wall
clock's pace, and arm state is published from inside the physics loop at `SONRT_SIM_STATE_RATE_HZ` of sim time. A second
trajectory while one runs is refused (busy). The watchdog: when the service that commands trajectories
(motion) loses its liveliness token mid-trajectory, the arm stops where it is.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import TypeVar

from schemas import endpoints
from schemas.arm import ArmModel, CameraInfo, CaptureRequest, JointTrajectory
from schemas.common import StopReply
from schemas.interface import Role
from schemas.settings import SimSettings
from schemas.sim import FaultReply, LayoutReply, SimFault
from services.sim_arm.simulator import SimError, Simulator, SlotBlocked
from sonrt.bus import Encoded, Liveliness, ServiceError
from sonrt.robot_description import simulated_model

COMMANDER = Role.MOTION  # the role that sends trajectories: the watchdog stops the arm when it goes
IDLE_SLICE_S = 0.02  # wall time the idle loop waits for work before it advances physics
T = TypeVar("T")


class PhysicsThread:
    """Runs jobs on the simulator one at a time; idles physics in between."""

    def __init__(self, sim: Simulator):
        self.sim = sim
        self._jobs: queue.Queue[tuple[Callable[[], object], Future] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="sim_arm:physics", daemon=True)
        self._thread.start()

    def call(self, job: Callable[[], T]) -> T:
        future: Future = Future()
        self._jobs.put((job, future))
        return future.result()

    def stop(self) -> None:
        self._jobs.put(None)
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        last = time.monotonic()
        while True:
            try:
                item = self._jobs.get(timeout=IDLE_SLICE_S)
            except queue.Empty:
                now = time.monotonic()
                self.sim.idle(min(now - last, 0.1))  # time passes between requests, as in a real cell
                last = now
                continue
            if item is None:
                return
            job, future = item
            try:
                future.set_result(job())
            except BaseException as exc:  # handed to the waiting handler, which answers with an error
                future.set_exception(exc)
            last = time.monotonic()


def setup(node) -> Callable[[], None]:
    sim = Simulator(settings=SimSettings())  # SONRT_SIM_* over the defaults
    state = node.publisher(endpoints.arm_state)
    sim.add_step_listener(lambda: state.put(sim.arm_state()), 1.0 / sim.settings.state_rate_hz)
    physics = PhysicsThread(sim)
    keys = node.keys

    def on_physics(work: Callable[[T], object]) -> Callable[[T], object]:
        def handler(request: T) -> object:
            try:
                return physics.call(lambda: work(request))
            except SlotBlocked as exc:  # possible later: the asker may wait and try again
                raise ServiceError("blocked", str(exc)) from exc
            except SimError as exc:
                raise ServiceError("invalid_request", str(exc)) from exc

        return handler

    execute = on_physics(sim.execute)

    def execute_one_at_a_time(trajectory: JointTrajectory):
        refused = sim.refusal(trajectory)
        if refused is not None:
            return refused
        if not executing.acquire(blocking=False):
            raise ServiceError("busy", "a trajectory is running: stop it first, or wait for its reply")
        try:
            return execute(trajectory)
        finally:
            executing.release()

    executing = threading.Lock()
    node.serve(endpoints.arm_execute, execute_one_at_a_time, workers=2)  # the second answers "busy"

    def on_gone(name: str) -> None:
        """The watchdog: no trajectory goes on without its commander (gone, or this arm cut off from it)."""
        if name == COMMANDER:
            stopped = sim.request_stop(f"{COMMANDER} is gone (watchdog)")
            node.log.warning(
                "watchdog: %s is gone: %s",
                COMMANDER,
                "stopping the trajectory in flight" if stopped else "no trajectory in flight; holding",
            )

    watchdog = Liveliness.of_cell(node.session, keys, on_gone=on_gone)
    # Not through the physics thread: that one is busy running the trajectory to be stopped.
    node.serve(endpoints.arm_stop, lambda r: StopReply(stopping=sim.request_stop(r.reason)))
    model = ArmModel(urdf=simulated_model(sim.cell.robot), source="simulator")
    node.serve(endpoints.arm_model, lambda _r: model)
    node.serve(endpoints.gripper_move, on_physics(sim.gripper_move))
    node.serve(endpoints.gripper_grasp, on_physics(sim.gripper_grasp))
    frames = node.publisher(endpoints.camera_frames)

    def capture(request: CaptureRequest):
        if sim.frame_lost():
            node.log.warning("capture: an injected fault loses this frame (no reply)")
            return None
        frame = Encoded.of(sim.capture(request))  # once, for both
        frames.put(frame)  # streamed as a camera driver does, for the recorder; the reply goes to the asker
        return frame

    node.serve(endpoints.camera_capture, on_physics(capture))
    node.serve(
        endpoints.camera_info,
        lambda _query: CameraInfo(intrinsics=sim.camera_intrinsics(), depth_scale=1.0, device="MuJoCo simulator"),
    )
    node.serve(endpoints.sim_reset, on_physics(lambda r: LayoutReply(layout=sim.reset(layout=r.layout, seed=r.seed))))
    node.serve(endpoints.sim_truth, on_physics(lambda _r: sim.truth()))
    node.serve(
        endpoints.sim_disturb,
        on_physics(lambda r: LayoutReply(layout=sim.disturb(r.src, r.dst, r.action, r.cls))),
    )

    def inject(fault: SimFault) -> FaultReply:
        sim.inject_fault(fault)
        return sim.faults()

    node.serve(endpoints.sim_fault, on_physics(inject))

    def cleanup() -> None:
        watchdog.close()
        physics.call(sim.close)  # the renderer's GL context is current on the physics thread only
        physics.stop()

    return cleanup
