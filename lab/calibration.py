"""A calibration of the simulated cell in one process, as the cell runs it over the bus: motion's views
(aimed with cell.yaml's mount, as a cell told nothing would aim them), collision-checked motions there,
a capture and the board's detection per view, then the solve. For the calibration benchmark and the
render tests; the sim's truth says how close it came."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from schemas.arm import CaptureRequest
from schemas.calibration import BoardObservation, CalibrationSolveReply, CalibrationSolveRequest
from schemas.common import Pose
from services.motion.executor import execute_plan, plan_reply
from services.motion.primitives import Planner
from services.perception.calibration import observe_board, solve_calibration
from services.sim_arm.simulator import Simulator
from sonrt.camera import CameraPose, mount_transform
from sonrt.transforms import from_pose, rotation_angle


@dataclass
class SimCalibration:
    observations: list[BoardObservation]
    reply: CalibrationSolveReply
    robot_s: float  # arm motion time, sim seconds
    compute_s: dict[str, float] = field(default_factory=dict)  # view planning, motion planning, detection, solving

    def error(self, sim: Simulator) -> tuple[float, float]:
        """The result against the real mount: position [mm] and rotation [deg] apart."""
        return mount_error(self.reply.mount, sim)


def mount_error(mount: Pose, sim: Simulator) -> tuple[float, float]:
    estimate, real = from_pose(mount), from_pose(sim.truth().camera_mount)
    return (
        float(np.linalg.norm(estimate.translation - real.translation) * 1e3),
        float(np.degrees(rotation_angle(estimate.rotation, real.rotation))),
    )


def move(sim: Simulator, planner: Planner, q) -> float:
    """A collision-checked motion to `q`, as motion plans it for the executive; the motion time [s]."""
    plan = planner.move_to(np.array(sim.arm_state().q), np.asarray(q, float), {}, label="joints")
    return execute_plan(sim, plan_reply("joints", plan)).executed_duration_s


def calibrate(sim: Simulator, planner: Planner, views: int, go_home: bool = True) -> SimCalibration:
    cell = sim.cell
    timers = dict(views=0.0, motion=0.0, detect=0.0, solve=0.0)
    start = time.perf_counter()
    planned = planner.calibration_views(
        views, mount_transform(cell.camera), cell.camera.mount_frame, np.array(sim.arm_state().q)
    )
    timers["views"] = time.perf_counter() - start
    observations, robot = [], 0.0
    for goal in [v.q for v in planned] + ([np.array(cell.poses.home)] if go_home else []):
        start = time.perf_counter()
        plan = planner.move_to(np.array(sim.arm_state().q), goal, {}, label="joints")
        timers["motion"] += time.perf_counter() - start
        robot += execute_plan(sim, plan_reply("joints", plan)).executed_duration_s
        if len(observations) == len(planned):
            break  # the way home
        frame = sim.capture(CaptureRequest(depth=False))
        start = time.perf_counter()
        observations.append(observe_board(frame, cell.calibration_board))
        timers["detect"] += time.perf_counter() - start
    start = time.perf_counter()
    reply = solve_calibration(
        CalibrationSolveRequest(observations=observations),
        CameraPose(cell.camera),
        cell.camera.mount_frame,
        cell.calibration_board,
        cell.camera,
    )
    timers["solve"] = time.perf_counter() - start
    return SimCalibration(observations, reply, robot, timers)
