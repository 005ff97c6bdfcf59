"""Running a plan's steps on an arm: stops at the first failed step, and tells a reflex stop apart."""

import pytest

from schemas.arm import ExecuteReply, GripperReply, JointTrajectory, TrajectorySample
from schemas.motion import MotionPlanReply, PlannedStep
from services.motion.executor import ExecutionError, execute_plan

Q = [0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8]


class ScriptedArm:
    """Answers trajectories with the scripted replies, in order; records what it was asked to do."""

    def __init__(self, replies: list[ExecuteReply]):
        self.replies = replies
        self.done: list[str] = []
        self.finger_speeds: list[float] = []

    def execute(self, trajectory: JointTrajectory) -> ExecuteReply:
        self.done.append("trajectory")
        return self.replies.pop(0)

    def gripper_move(self, request) -> GripperReply:
        self.done.append("gripper_move")
        self.finger_speeds.append(request.speed)
        return GripperReply(width=request.width, holding=False, sim_time=0.0, duration_s=0.25)

    def gripper_grasp(self, request) -> GripperReply:
        self.done.append("gripper_grasp")
        return GripperReply(width=request.width, holding=True, sim_time=0.0)


def _reply(ok: bool = True, stopped: bool = False, error: str | None = None) -> ExecuteReply:
    return ExecuteReply(ok=ok, duration_s=1.0, max_tracking_error=0.001, final_q=Q, stopped=stopped, error=error)


def _place_plan() -> MotionPlanReply:
    trajectory = JointTrajectory(samples=[TrajectorySample(t=0.0, q=Q), TrajectorySample(t=1.0, q=Q)])
    steps = [
        PlannedStep(kind="trajectory", label="pre-place, insert and lower", trajectory=trajectory, duration_s=1.0),
        PlannedStep(kind="gripper_move", label="release", width=0.08, speed=0.1),
        PlannedStep(kind="trajectory", label="retreat", trajectory=trajectory, duration_s=1.0),
    ]
    return MotionPlanReply(primitive="place", steps=steps, duration_s=2.0, checks=[])


def test_every_step_runs_in_order():
    arm = ScriptedArm([_reply(), _reply()])
    reply = execute_plan(arm, _place_plan())
    assert arm.done == ["trajectory", "gripper_move", "trajectory"]
    assert [s.ok for s in reply.steps] == [True, True, True]


def test_the_robot_time_counts_the_fingers_at_the_planned_speed():
    arm = ScriptedArm([_reply(), _reply()])
    reply = execute_plan(arm, _place_plan())
    assert arm.finger_speeds == [0.1]
    assert reply.executed_duration_s == pytest.approx(2.25)  # two trajectories and the release


def test_a_reflex_stop_ends_the_plan_before_the_release_and_says_it_was_a_stop():
    arm = ScriptedArm([_reply(ok=False, stopped=True, error="stopped by the collision reflex at t=0.5s")])
    with pytest.raises(ExecutionError, match="pre-place, insert and lower: stopped by the collision reflex") as error:
        execute_plan(arm, _place_plan())
    assert error.value.stopped
    assert arm.done == ["trajectory"]  # the book was not released


def test_a_refused_trajectory_is_not_a_stop():
    arm = ScriptedArm([_reply(ok=False, error="trajectory starts 0.3 rad from the arm's position")])
    with pytest.raises(ExecutionError) as error:
        execute_plan(arm, _place_plan())
    assert not error.value.stopped


def test_a_stop_request_ends_the_plan_before_its_next_step():
    arm = ScriptedArm([_reply(), _reply()])
    asked: list[str | None] = [None, "cancelled by request"]  # after the first step
    with pytest.raises(ExecutionError, match="stopped on request before release: cancelled by request") as error:
        execute_plan(arm, _place_plan(), lambda: asked.pop(0) if asked else "cancelled by request")
    assert error.value.stopped and arm.done == ["trajectory"]
