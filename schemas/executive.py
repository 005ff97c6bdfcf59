"""The executive's messages: REST bodies, the job record and the job events.

A job sorts the shelf (kind `sort`) or calibrates the camera mount (kind `calibrate`). Its coarse
`state` is what a user asks about (queued, running, succeeded, failed, cancelled); its `phase` is where
the state machine is (scanning, grasping, calibrating, ...). Every phase change, every finished move,
every calibration view and result and every drift alarm is a `JobEvent`, published on
`Keys.executive_events` and kept with the job.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from schemas.calibration import CameraCalibration
from schemas.common import Message, Token
from schemas.perception import MountCheck
from schemas.sorter import Move
from schemas.target import MAX_SLOTS, BoundedToken, TargetToken

# needs_help: the job waits for a person (a book off the shelf, a lying book) and goes on after
# `POST /jobs/{id}/resume`; interrupted: the executive stopped while the job was active (no thread runs
# it any more), a resume continues it from a fresh scan.
JobState = Literal["queued", "running", "needs_help", "succeeded", "failed", "cancelled", "interrupted"]
JobKind = Literal["sort", "calibrate"]
EventKind = Literal["transition", "move", "progress", "calibration_drift", "calibration"]
Phase = Literal[
    "queued",
    "scanning",
    "planning",
    "moving_to_pick",
    "grasping",
    "verifying_grasp",
    "moving_to_place",
    "placing",
    "verifying_place",
    "final_verification",
    "calibrating",
    "paused",
    "needs_help",
    "succeeded",
    "failed",
    "cancelled",
    "interrupted",
]
# States no thread moves on from: a job ended; an interrupted one only by a resume (a new run of it).
TERMINAL_STATES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled", "interrupted"})

# In a perceived shelf: a slot perception sees occupied by something of no known color (left where it stands)
UNKNOWN_OBJECT = "?"


class SortRequest(Message):
    """Body of `POST /sort`; without a target the cell config's `default_target` is used."""

    target: list[BoundedToken] | None = Field(
        None, max_length=MAX_SLOTS, description='one token per slot: an item class, null (empty) or "*" (don\'t care)'
    )


class JobAccepted(Message):
    """The answer to `POST /sort` and `POST /calibrate`: the job is queued."""

    job_id: str
    state: JobState


class MoveRecord(Message):
    """One executed pick-and-place."""

    index: int = Field(ge=0, description="0-based count of moves done in this job")
    item: str
    src: int = Field(ge=0)
    dst: int = Field(ge=0)
    grasp_attempts: int = Field(ge=1)
    robot_motion_s: float = Field(ge=0, description="robot time of this move, sim seconds: motion, fingers, captures")
    wall_s: float = Field(ge=0, description="wall time from the start of the pick to the end of the place")


class JobRecord(Message):
    job_id: str
    kind: JobKind = "sort"
    state: JobState
    phase: Phase
    target: list[TargetToken] = Field(default_factory=list, description="a sort's target (empty for a calibration)")
    initial_shelf: list[Token] | None = None
    final_shelf: list[Token] | None = Field(None, description="the last perceived shelf of this job")
    moves_planned: int = Field(0, ge=0, description="moves in the latest plan plus those done before it")
    moves_done: int = Field(0, ge=0)
    replans: int = Field(0, ge=0)
    grasp_retries: int = Field(0, ge=0)
    place_retries: int = Field(0, ge=0, description="carries the collision reflex stopped and that were tried again")
    scans: int = Field(0, ge=0, description="camera captures taken")
    robot_motion_s: float = Field(
        0.0, ge=0, description="total robot time, sim seconds: arm motion, fingers and captures (`capture_s`)"
    )
    capture_s: float = Field(
        0.0, ge=0, description="the robot time of the captures, in `robot_motion_s`: a frame period each [s]"
    )
    recalibrations: int = Field(0, ge=0, description="calibrations a drift alarm started during this job")
    drift_alarms: list[MountCheck] = Field(default_factory=list, description="the mount checks that raised an alarm")
    max_mount_shift_mm: float = Field(
        0.0, ge=0, description="the largest median book shift any scan of this job measured"
    )
    calibration: CameraCalibration | None = Field(None, description="the last calibration this job measured")
    calibration_applied: bool | None = Field(
        None, description="whether it was put in force (not on a dry run, or a result too inconsistent)"
    )
    created_at: float = Field(description="unix time the job was accepted")
    started_at: float | None = None
    finished_at: float | None = None
    error: str | None = None
    help_needed: str | None = Field(
        None, description="while needs_help: what a person must do before `POST /jobs/{id}/resume`"
    )
    helped: int = Field(0, ge=0, description="times the job needed a person and was resumed")
    resumed_runs: int = Field(0, ge=0, description="times an interrupted run of this job was resumed")
    move_in_progress: Move | None = Field(
        None, description="the move being executed (picked, not yet placed), for a resume"
    )
    moves: list[MoveRecord] = Field(default_factory=list)


class JobEvent(Message):
    """One transition of a job's state machine (kind `transition`), one finished move (`move`), a step of
    progress within a phase (`progress`: a calibration view), a mount check that raised an alarm
    (`calibration_drift`) or a finished calibration (`calibration`)."""

    job_id: str
    seq: int = Field(ge=0, description="0-based, increasing within a job")
    kind: EventKind
    from_phase: Phase
    to_phase: Phase
    state: JobState = Field(description="the job's coarse state after this event")
    reason: str
    time: float = Field(description="unix time")
    moves_done: int = Field(ge=0)
    moves_planned: int = Field(ge=0)
    move: MoveRecord | None = None
    mount_check: MountCheck | None = None
    calibration: CameraCalibration | None = None


class JobList(Message):
    jobs: list[JobRecord]


class ShelfView(Message):
    """`GET /shelf`: the last shelf the executive perceived (never simulation truth)."""

    slots: list[Token] | None = Field(description="null until a first scan")
    problems: list[str] = Field(default_factory=list, description="anomalies perception reported in that scan")
    perceived_at: float | None = None
    job_id: str | None = Field(None, description="the job whose scan it was")


class Health(Message):
    """`GET /health`: which services have their liveliness token on the bus."""

    ok: bool = Field(description="every service the executive depends on is alive")
    alive: dict[str, bool]
    active_job: str | None = None


class ApiError(Message):
    """Body of every 4xx/5xx answer."""

    error: str


class CellLayout(Message):
    """`GET /cell`: what a client needs to draw the shelf and edit a target (the operator console)."""

    rows: int = Field(ge=1)
    slots_per_row: int = Field(ge=1)
    classes: dict[str, str] = Field(description="item class -> its books' colour, CSS #rrggbb (cell.yaml's rgba)")
    default_target: list[TargetToken]
    can_calibrate: bool = Field(description="the cell has a calibration board: POST /calibrate can run")
    unknown_object: str = Field(UNKNOWN_OBJECT, description="the token of a slot holding something of no known colour")
