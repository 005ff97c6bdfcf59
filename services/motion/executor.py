"""Running a motion plan on an arm: the simulator object itself, or the arm service over Zenoh.

Anything with the Panda driver's three calls (execute, gripper_move, gripper_grasp) is an arm, so
tests drive the real simulator directly and the service drives it through requests.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from schemas.arm import Contact, ExecuteReply, GripperGrasp, GripperMove, GripperReply, JointTrajectory
from schemas.motion import MotionExecuteReply, MotionPlanReply, PlannedStep, Primitive, StepOutcome
from services.motion.primitives import MotionPlan


class Arm(Protocol):
    def execute(self, trajectory: JointTrajectory) -> ExecuteReply: ...

    def gripper_move(self, request: GripperMove) -> GripperReply: ...

    def gripper_grasp(self, request: GripperGrasp) -> GripperReply: ...


class ExecutionError(Exception):
    """The arm failed a step (refused a trajectory, or the grasp closed on nothing); `stopped` when its
    collision reflex stopped it mid-trajectory (it holds there, and the later steps were not run);
    `unreachable` when the arm did not answer at all (gone, or cut off from the network)."""

    def __init__(
        self,
        message: str,
        outcomes: list[StepOutcome],
        contacts: list[Contact],
        stopped: bool = False,
        unreachable: bool = False,
    ):
        super().__init__(message)
        self.outcomes = outcomes
        self.contacts = contacts
        self.stopped = stopped
        self.unreachable = unreachable


def plan_reply(primitive: Primitive, plan: MotionPlan) -> MotionPlanReply:
    steps = [
        PlannedStep(
            kind=step.kind,
            label=step.label,
            trajectory=step.trajectory.to_message(grasped_book_allowed=step.holding) if step.trajectory else None,
            duration_s=step.trajectory.duration if step.trajectory else 0.0,
            width=step.width,
            speed=step.speed,
        )
        for step in plan.steps
    ]
    return MotionPlanReply(primitive=primitive, steps=steps, duration_s=plan.duration, checks=plan.checks)


def execute_plan(
    arm: Arm, reply: MotionPlanReply, stop_requested: Callable[[], str | None] = lambda: None
) -> MotionExecuteReply:
    """Run every step in order; stop at the first that fails (raising ExecutionError), or before the next
    step once `stop_requested()` gives a reason."""
    outcomes: list[StepOutcome] = []
    contacts: list[Contact] = []
    stopped = False
    for step in reply.steps:
        reason = stop_requested()
        if reason is not None:
            raise ExecutionError(f"stopped on request before {step.label}: {reason}", outcomes, contacts, stopped=True)
        if step.kind == "trajectory":
            result = arm.execute(step.trajectory)
            stopped = result.stopped
            contacts += result.contacts
            outcome = StepOutcome(label=step.label, ok=result.ok, duration_s=result.duration_s, error=result.error)
        elif step.kind == "gripper_move":
            gripper = arm.gripper_move(GripperMove(width=step.width, **_speed(step)))
            outcome = StepOutcome(label=step.label, ok=True, duration_s=gripper.duration_s, holding=gripper.holding)
        else:
            gripper = arm.gripper_grasp(GripperGrasp(width=step.width, **_speed(step)))
            error = None if gripper.holding else f"the grasp closed to {gripper.width * 1e3:.1f} mm and holds nothing"
            outcome = StepOutcome(
                label=step.label,
                ok=gripper.holding,
                duration_s=gripper.duration_s,
                holding=gripper.holding,
                error=error,
            )
        outcomes.append(outcome)
        if not outcome.ok:
            raise ExecutionError(f"{step.label}: {outcome.error}", outcomes, contacts, stopped)
    executed = sum(o.duration_s for o in outcomes)
    return MotionExecuteReply(plan=reply, steps=outcomes, executed_duration_s=executed, contacts=contacts)


def _speed(step: PlannedStep) -> dict[str, float]:
    """The planned finger speed, else the arm's default."""
    return {} if step.speed is None else {"speed": step.speed}
