"""Scripted pick-and-place for the simulator's physics tests: Pinocchio IK on the same Panda model,
straight tool lines sampled every centimeter, executed as joint trajectories in the simulator.

This is test scaffolding, not the motion service: no collision checking, fixed grasp geometry.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from schemas.arm import GripperGrasp, GripperMove, JointTrajectory, TrajectorySample
from services.motion.ik import solve_ik
from services.sim_arm.simulator import Simulator
from sonrt.robot_model import V_MAX, load_arm_model

# Tool frame for a grasp from the front: approach along +x, fingers closing along y, hand "up" = +z.
FRONT_GRASP = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
# The same grasp with the hand turned over about its approach axis (hand "up" = -z).
FRONT_GRASP_TURNED = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# Seeds in the elbow-up family that reaches a level tool at shelf height.
SEEDS = [
    np.array(s)
    for s in ([0, -0.3, 0, -2.0, 0, 3.2, 0.785], [0, 0.2, 0, -1.6, 0, 3.3, 0.785], [0, -0.7, 0, -2.6, 0, 3.0, 0.785])
]
PAD_DEPTH_INTO_BOOK = 0.03  # m, tool point behind the book's front face
LIFT = 0.015  # m, clearance over the board while the book moves
RETRACT_MARGIN = 0.02  # m, the pulled-out book's back this far in front of the shelf
LINE_STEP = 0.01  # m between IK samples on a straight line
SPEED_FRACTION = 0.3  # of the joint velocity limits


class PlanError(RuntimeError):
    pass


class ScriptedArm:
    def __init__(self, sim: Simulator):
        self.sim = sim
        self.rotation = FRONT_GRASP
        self.arm = load_arm_model()
        self.shelf = sim.cell.shelf

    def q(self) -> np.ndarray:
        return np.array(self.sim.arm_state().q)

    def ik(self, position: np.ndarray, seed: np.ndarray | None) -> np.ndarray:
        target = pin.SE3(self.rotation, np.asarray(position, dtype=float))
        # Joint 7 turns the hand about its approach axis: a turned hand is the same seed half a turn on.
        seeds = SEEDS if self.rotation is FRONT_GRASP else [s - [0, 0, 0, 0, 0, 0, np.pi] for s in SEEDS]
        for s in ([seed] if seed is not None else []) + seeds:
            result = solve_ik(self.arm, target, s, max_restarts=0)
            if result.success:
                return result.q
        raise PlanError(f"no IK solution for the tool at {np.round(position, 3)}")

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        data = self.arm.model.createData()
        pin.framesForwardKinematics(self.arm.model, data, q)
        return data.oMf[self.arm.tool_frame_id].translation.copy()

    # trajectories
    def joint_move(self, goal: np.ndarray) -> None:
        self._run([self.q(), goal])

    def line_to(self, position: np.ndarray) -> None:
        q = self.q()
        start = self.tool_position(q)
        n = max(1, int(np.ceil(np.linalg.norm(position - start) / LINE_STEP)))
        path = [q]
        for k in range(1, n + 1):
            # Solving every point from the same seeds keeps the whole line in one IK family; chaining
            # from the previous point drifts into the other one along joint 6's limit.
            q = self.ik(start + (position - start) * k / n, None)
            if np.max(np.abs(q - path[-1])) > 0.3:
                raise PlanError(f"IK branch jump on the line to {np.round(position, 3)}")
            path.append(q)
        self._run(path)

    def _run(self, path: list[np.ndarray]) -> None:
        """Time the path with a smooth (cubic) profile per segment at a fraction of the velocity limits."""
        samples, t = [], 0.0
        for a, b in zip(path, path[1:]):
            duration = max(0.05, 1.5 * float(np.max(np.abs(b - a) / (SPEED_FRACTION * V_MAX))))
            for s in np.linspace(0, 1, max(2, int(duration / 0.02)) + 1)[1:]:
                blend = 3 * s**2 - 2 * s**3
                velocity = (6 * s - 6 * s**2) / duration * (b - a)
                q = a + blend * (b - a)
                samples.append(TrajectorySample(t=t + s * duration, q=q.tolist(), dq=velocity.tolist()))
            t += duration
        reply = self.sim.execute(JointTrajectory(samples=samples))
        self.contacts = getattr(self, "contacts", []) + reply.contacts
        if not reply.ok:
            raise PlanError(reply.error)

    # the task
    def grasp_point(self, slot: int, book_size: tuple[float, float, float]) -> np.ndarray:
        x, y, z = self.shelf.slot_floor(slot)
        thickness, depth, height = book_size
        return np.array([x - depth / 2 + PAD_DEPTH_INTO_BOOK, y, z + height / 2])

    def retract_x(self, book_size: tuple[float, float, float]) -> float:
        """Tool x where the held book is clear of the shelf."""
        return self.shelf.front_x - RETRACT_MARGIN - book_size[1] + PAD_DEPTH_INTO_BOOK

    def pick(self, slot: int, book_size: tuple[float, float, float], force: float = 40.0) -> bool:
        grasp = self.grasp_point(slot, book_size)
        front = np.array([self.retract_x(book_size), grasp[1], grasp[2]])
        self.sim.gripper_move(GripperMove(width=0.075))
        self.joint_move(self.ik(front, None))
        self.line_to(grasp)
        reply = self.sim.gripper_grasp(GripperGrasp(width=book_size[0], force=force))
        self.line_to(grasp + [0, 0, LIFT])
        self.line_to(front + [0, 0, LIFT])
        return reply.holding

    def turn_hand(self) -> None:
        """Turn the hand over about its approach axis (joint 7 by half a turn), book and all."""
        q = self.q()
        q[6] += -np.pi if q[6] > 0 else np.pi
        self.rotation = FRONT_GRASP_TURNED if self.rotation is FRONT_GRASP else FRONT_GRASP
        self.joint_move(q)

    def place(self, slot: int, book_size: tuple[float, float, float]) -> None:
        grasp = self.grasp_point(slot, book_size)
        front = np.array([self.retract_x(book_size), grasp[1], grasp[2] + LIFT])
        self.line_to(front)  # a straight carry keeps the book clear of the shelf's front edges
        self.line_to(grasp + [0, 0, LIFT])
        self.line_to(grasp + [0, 0, 0.003])
        self.sim.gripper_move(GripperMove(width=0.075))
        self.line_to(front)
