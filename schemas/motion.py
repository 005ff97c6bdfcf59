"""Motion service messages: plan a primitive (and optionally run it on the arm).

Served on `Keys.motion_plan` (plan only) and `Keys.motion_execute` (plan, then execute on the arm).
Errors come back as `ErrorReply` with kind "invalid_request", "unreachable", "collision", "arm_error"
(the arm refused or failed a step), "arm_unreachable" (the arm did not answer: gone or cut off) or
"arm_stopped" (its collision reflex, or a stop request on `Keys.motion_stop`, stopped it: it holds where
it stopped, still holding whatever it held, and the plan's later steps were not run).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from schemas.arm import Contact, JointTrajectory
from schemas.common import Finite, FiniteVec3, Message

Vec3 = FiniteVec3
Size3 = tuple[Annotated[float, Field(gt=0, allow_inf_nan=False)], ...]
Primitive = Literal["home", "view", "pick", "place", "joints"]
Strategy = Literal["direct", "via_home"]
# Motions are time-scaled by this fraction of their limits (which are already a share of Franka's).
DEFAULT_SPEED_FACTOR = 1.0


class BookObstacle(Message):
    """A standing book the arm must avoid, where perception saw it."""

    centroid: Vec3 = Field(description="center of the book in the robot base frame [m]")
    size: Size3 | None = Field(
        None,
        min_length=3,
        max_length=3,
        description="thickness (along the row), depth, height [m]; default: the cell's book size",
    )


class MotionRequest(Message):
    primitive: Primitive
    centroid: Vec3 | None = Field(None, description="pick: perceived center of the book to pick [m]")
    slot: int | None = Field(None, ge=0, description="place: the slot to put the held book in")
    row: int | None = Field(
        None,
        ge=0,
        description="view: the shelf row to look at (0 = top); place: the row to look at next (the motion ends at its view pose)",
    )
    q_goal: list[Finite] | None = Field(
        None, description="joints: the configuration to move to (collision-checked, as every motion)"
    )
    book_size: Size3 | None = Field(
        None, min_length=3, max_length=3, description="size of the book picked or held; default: the cell's book size"
    )
    holding: bool = Field(
        False, description="home and view: the hand holds a book of book_size, which the motion must keep clear too"
    )
    obstacles: list[BookObstacle] = Field(default_factory=list, description="every other book on the shelf")
    strategy: Strategy = Field(
        "direct", description="direct: straight to the next pre-pose; via_home: the paper's home visits"
    )
    speed_factor: float = Field(
        DEFAULT_SPEED_FACTOR, gt=0, le=1, description="time scaling of the motion's limits (0.5: half the speed)"
    )
    q_start: list[Finite] | None = Field(None, description="start configuration; default: the arm's present one")
    then: MotionRequest | None = Field(
        None,
        description="pick (execute): the place expected next, planned while the pick runs; the next execute uses "
        "that plan if it asks for this same place and the arm stands where the pick ended, else plans anew",
    )

    @model_validator(mode="after")
    def _needs(self) -> MotionRequest:
        if self.then is not None:
            if self.primitive != "pick" or self.then.primitive != "place":
                raise ValueError("'then' is a place, planned ahead during a pick")
            if self.then.q_start is not None or self.then.then is not None:
                raise ValueError("'then' starts where the pick ends: no q_start, and no 'then' of its own")
        if self.primitive == "pick" and self.centroid is None:
            raise ValueError("a pick needs the perceived 'centroid' of the book")
        if self.primitive == "place" and self.slot is None:
            raise ValueError("a place needs the target 'slot'")
        if self.primitive == "view" and self.row is None:
            raise ValueError("a view needs the shelf 'row' to look at")
        if self.primitive == "joints" and self.q_goal is None:
            raise ValueError("a joints motion needs 'q_goal'")
        for name in ("q_start", "q_goal"):
            values = getattr(self, name)
            if values is not None and len(values) != 7:
                raise ValueError(f"{name} needs 7 joint values, got {len(values)}")
        return self


class PlannedStep(Message):
    kind: Literal["trajectory", "gripper_move", "gripper_grasp"]
    label: str
    trajectory: JointTrajectory | None = None
    duration_s: float = Field(
        0.0, description="trajectory duration [s]; 0 for gripper actions (the arm reports their time)"
    )
    width: float | None = Field(None, description="gripper target (move) or expected object width (grasp) [m]")
    speed: float | None = Field(None, gt=0, le=0.2, description="gripper steps: finger speed [m/s]")


class MotionPlanReply(Message):
    primitive: Primitive
    steps: list[PlannedStep]
    duration_s: float = Field(description="total trajectory time [s]")
    checks: list[str] = Field(description="what each trajectory was verified against (limits, dense collision check)")

    def final_q(self) -> list[float] | None:
        """Where the arm stands after the plan: the last sample of its last trajectory."""
        trajectories = [step.trajectory for step in self.steps if step.trajectory is not None]
        return trajectories[-1].samples[-1].q if trajectories else None


class StepOutcome(Message):
    label: str
    ok: bool
    duration_s: float = Field(description="executed time (sim or arm) [s]")
    holding: bool | None = Field(None, description="for gripper steps: the gripper reports an object held")
    error: str | None = None


class MotionExecuteReply(Message):
    plan: MotionPlanReply
    steps: list[StepOutcome]
    executed_duration_s: float
    contacts: list[Contact] = Field(default_factory=list, description="arm contacts the arm reported")
    planning_s: float = Field(0.0, ge=0, description="wall time from the request to the plan's first step [s]")
    planned_ahead: bool = Field(False, description="the plan was made while the primitive before it ran ('then')")
