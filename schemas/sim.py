"""Simulation-only messages (reset, truth, disturb, fault); the simulator's settings are `schemas.settings.SimSettings`.

Only tests, evaluation and the CLI use these; no robot service may, since a real cell has no truth.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from schemas.common import Message, Pose, Token, Vec3

SlipWhen = Literal["transfer", "lift"]


class SimReset(Message):
    """Exactly one of `layout` (one token per slot) or `seed` (a reproducible random layout)."""

    layout: list[Token] | None = None
    seed: int | None = Field(None, ge=0)

    @model_validator(mode="after")
    def _one_of(self) -> SimReset:
        if (self.layout is None) == (self.seed is None):
            raise ValueError("give exactly one of 'layout' or 'seed'")
        return self


class LayoutReply(Message):
    layout: list[Token]


class BookTruth(Message):
    id: str
    color: str = Field(description="the book's class")
    position: Vec3 = Field(description="center of the book in the robot base frame [m]")
    slot: int | None = Field(description="the slot the book stands upright in, or None")
    upright: bool
    held: bool = Field(False, description="between the fingers of the hand")


class SimTruthRequest(Message):
    pass


class SimTruth(Message):
    layout: list[Token]
    books: list[BookTruth]
    sim_time: float
    camera_mount: Pose = Field(
        description="the real optical frame in the mount frame, injected faults included, in cell.yaml's camera.mount_* convention"
    )
    calibration_board: Pose | None = Field(
        None, description="the board frame (OpenCV's, at its first corner) in the base frame"
    )
    arm_contacts: list[str] = Field(
        default_factory=list,
        description="since the last reset: each arm part-thing pair that touched (the held book aside)",
    )
    max_tracking_error: float = Field(
        0.0, ge=0, description="since the last reset: the servos' worst joint tracking error [rad]"
    )


PersonAction = Literal["move", "take", "return", "knock", "add"]


class SimDisturb(Message):
    """A person at the shelf. `move`: the upright book in `src` to the empty slot `dst`; `take`: the book in
    `src` off the shelf (onto the floor behind the robot); `return`: a book in no slot (dropped, taken,
    knocked over; of class `cls` if given) upright into the empty slot `dst`; `knock`: the book in `src`
    falls over onto its side where it stands; `add`: a book the cell does not own, of class `cls` (one of the
    cell's first class, or `grey`: a color no class has), into the empty slot `dst`. Refused (kind
    `blocked`) while the robot is in the way."""

    action: PersonAction = "move"
    src: int | None = Field(None, ge=0)
    dst: int | None = Field(None, ge=0)
    cls: str | None = Field(
        None, description="return: the class of the book to put back (default: any book in no slot)"
    )

    @model_validator(mode="after")
    def _slots_of_the_action(self) -> SimDisturb:
        needs = {
            "move": ("src", "dst"),
            "take": ("src",),
            "return": ("dst",),
            "knock": ("src",),
            "add": ("dst", "cls"),
        }[self.action]
        missing = [name for name in needs if getattr(self, name) is None]
        if missing:
            raise ValueError(f"{self.action} needs {' and '.join(missing)}")
        return self


class SimFault(Message):
    """Faults for tests and evaluation; unset fields leave that fault as it is."""

    slip_next_grasp: bool | None = Field(None, description="the next grasp slips and the book drops")
    slip_when: SlipWhen | None = Field(
        None,
        description='"transfer": the book drops once it is out of its slot (the paper\'s failure); '
        '"lift": an incomplete grasp, the book slides out of the fingers as it is lifted and falls back into its slot',
    )
    camera_mount_offset_xyz: Vec3 | None = Field(None, description="real mount minus nominal, in the mount frame [m]")
    camera_mount_offset_rpy: Vec3 | None = Field(None, description="rotation of the real mount from the nominal [rad]")
    camera_principal_offset_px: tuple[float, float] | None = Field(
        None, description="the real principal point minus the configured (cx, cy) [px]: intrinsics nobody calibrated"
    )
    camera_focal_scale: float | None = Field(
        None, gt=0.9, lt=1.1, description="the real focal length over the configured one"
    )
    depth_noise: float | None = Field(None, ge=0, description="extra depth noise std at 1 m [m]")
    lose_frames: int | None = Field(None, ge=0, le=10, description="the next N capture requests are never answered")
    noise_burst_frames: int | None = Field(
        None, ge=0, le=10, description="the next N frames carry `noise_burst_depth` on top"
    )
    noise_burst_depth: float | None = Field(
        None, ge=0, le=0.5, description="a burst's extra depth noise std at 1 m [m]"
    )


class FaultReply(Message):
    slip_next_grasp: bool
    slip_when: SlipWhen
    camera_mount_offset_xyz: Vec3
    camera_mount_offset_rpy: Vec3
    camera_principal_offset_px: tuple[float, float]
    camera_focal_scale: float
    depth_noise: float
    lose_frames: int
    noise_burst_frames: int
    noise_burst_depth: float
